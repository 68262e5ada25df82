# BLF-SMC gains tuned by scripts/tune.py: trial 2 of 16, score 0.116 (objective funnel; the paper's gains: 0.596)
# on scenario case3, seed 0; 30 s per run; see results.md beside this file
# run: python3 scripts/run_sim.py --scenario case3 --params results/tune_case3_jr0.5/blf_smc.yaml
inner_loop:
  ros__parameters:
    law: blf_smc
    blf_smc.beta1: 21.558550293427444
    blf_smc.beta2: 49.501595537331944
    blf_smc.switching_gain: 3.833332156156665
