# BLF-SMC gains tuned by scripts/tune.py: trial 14 of 16, score 1.14 (objective funnel; the paper's gains: 2.17)
# on scenario case3, seed 0; 30 s per run; see results.md beside this file
# run: python3 scripts/run_sim.py --scenario case3 --params results/tune_case3/blf_smc.yaml
inner_loop:
  ros__parameters:
    law: blf_smc
    blf_smc.beta1: 215.14781448087555
    blf_smc.beta2: 7206.594081817383
    blf_smc.switching_gain: 59.36887013287256
