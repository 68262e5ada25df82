# TDE-SMC gains tuned by scripts/tune.py: trial 128 of 200, score 6.25e-04 (objective funnel; the paper's gains: 1.19e-03)
# on scenario case1, seed 0; 40 s per run; see results.md beside this file
# run: python3 scripts/run_sim.py --scenario case1 --params results/tune_case1/tde_smc.yaml
inner_loop:
  ros__parameters:
    law: tde_smc
    tde_smc.r1: 46.58271568524829
    tde_smc.r2: 3.7169007275674484
    tde_smc.sigma: 0.020238396370115135
    tde_smc.mu1: 1218.7304591952595
    tde_smc.mu2: 0.8454147548154805
