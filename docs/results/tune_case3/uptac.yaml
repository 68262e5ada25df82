# UPTAC gains tuned by scripts/tune.py: trial 2 of 16, score 2.07 (objective funnel; the paper's gains: 2.23)
# on scenario case3, seed 0; 30 s per run; see results.md beside this file
# run: python3 scripts/run_sim.py --scenario case3 --params results/tune_case3/uptac.yaml
inner_loop:
  ros__parameters:
    law: uptac
    uptac.lambda0: [21.558550293427444, 9.331133488258981]
    uptac.eta: 3.833332156156665
