# TDE-SMC gains tuned by scripts/tune.py: trial 188 of 200, score 1.06 (objective funnel; the paper's gains: 2.44)
# on scenario case3, seeds 0, 1, 2, 3, 4, 5, 6, 7; 30 s per run; see results.md beside this file
# run: python3 scripts/run_sim.py --scenario case3 --params results/tune_case3_jr1/tde_smc.yaml
inner_loop:
  ros__parameters:
    law: tde_smc
    tde_smc.r1: 1.990142455342507
    tde_smc.r2: 17.482512614498848
    tde_smc.sigma: 0.6023704178916031
    tde_smc.mu1: 320.7461103576127
    tde_smc.mu2: 0.9204379814720037
