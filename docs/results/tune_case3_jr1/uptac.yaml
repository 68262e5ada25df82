# UPTAC gains tuned by scripts/tune.py: trial 155 of 200, score 1.5 (objective funnel; the paper's gains: 2.3)
# on scenario case3, seeds 0, 1, 2, 3, 4, 5, 6, 7; 30 s per run; see results.md beside this file
# run: python3 scripts/run_sim.py --scenario case3 --params results/tune_case3_jr1/uptac.yaml
inner_loop:
  ros__parameters:
    law: uptac
    uptac.lambda0: [57.54817160166304, 6.577690159014589]
    uptac.eta: 0.033500367432298256
