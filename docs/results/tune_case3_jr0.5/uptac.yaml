# UPTAC gains tuned by scripts/tune.py: trial 0 of 16, score 1.08 (objective funnel; the paper's gains: 1.08)
# on scenario case3, seed 0; 30 s per run; see results.md beside this file
# run: python3 scripts/run_sim.py --scenario case3 --params results/tune_case3_jr0.5/uptac.yaml
inner_loop:
  ros__parameters:
    law: uptac
    uptac.lambda0: [10.0, 10.0]
    uptac.eta: 1.0
