# UPTAC gains tuned by scripts/tune.py: trial 29 of 40, score 6.63e-04 (objective funnel; the paper's gains: 4.50e-03)
# on scenario case1, seed 0; 40 s per run; see results.md beside this file
# run: python3 scripts/run_sim.py --scenario case1 --params results/tune_case1/uptac.yaml
inner_loop:
  ros__parameters:
    law: uptac
    uptac.lambda0: [63.75974742944273, 53.755967826914976]
    uptac.eta: 1.1821355573045105
