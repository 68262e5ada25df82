# TDE-SMC gains tuned by scripts/tune.py: trial 18 of 40, score 6.17e-04 (objective funnel; the paper's gains: 1.19e-03)
# on scenario case1, seed 0; 40 s per run; see results.md beside this file
# run: python3 scripts/run_sim.py --scenario case1 --params results/tune_case1/tde_smc.yaml
inner_loop:
  ros__parameters:
    law: tde_smc
    tde_smc.r1: 10.132578123911541
    tde_smc.r2: 3.791185402231521
    tde_smc.sigma: 0.303911920365435
    tde_smc.mu1: 873.3933637320303
    tde_smc.mu2: 4.3814763035863855
