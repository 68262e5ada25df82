# TDE-SMC gains tuned by scripts/tune.py: trial 8 of 16, score 1.12 (objective funnel; the paper's gains: 2.41)
# on scenario case3, seed 0; 30 s per run; see results.md beside this file
# run: python3 scripts/run_sim.py --scenario case3 --params results/tune_case3/tde_smc.yaml
inner_loop:
  ros__parameters:
    law: tde_smc
    tde_smc.r1: 420.82704367416164
    tde_smc.r2: 3.1708341856704383
    tde_smc.sigma: 0.03003504057597728
    tde_smc.mu1: 4.484381038453478
    tde_smc.mu2: 827.870038730835
