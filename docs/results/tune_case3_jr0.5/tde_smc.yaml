# TDE-SMC gains tuned by scripts/tune.py: trial 13 of 16, score 0.126 (objective funnel; the paper's gains: 0.31)
# on scenario case3, seed 0; 30 s per run; see results.md beside this file
# run: python3 scripts/run_sim.py --scenario case3 --params results/tune_case3_jr0.5/tde_smc.yaml
inner_loop:
  ros__parameters:
    law: tde_smc
    tde_smc.r1: 5.405763772768825
    tde_smc.r2: 0.25881649640546406
    tde_smc.sigma: 0.14885485594732797
    tde_smc.mu1: 60.88025079507528
    tde_smc.mu2: 2.7923276519824762
