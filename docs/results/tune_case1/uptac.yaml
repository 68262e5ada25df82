# UPTAC gains tuned by scripts/tune.py: trial 164 of 200, score 5.95e-04 (objective funnel; the paper's gains: 4.50e-03)
# on scenario case1, seed 0; 40 s per run; see results.md beside this file
# run: python3 scripts/run_sim.py --scenario case1 --params results/tune_case1/uptac.yaml
inner_loop:
  ros__parameters:
    law: uptac
    uptac.lambda0: [58.300751330040676, 67.60846138122619]
    uptac.eta: 3.0436056839682726
