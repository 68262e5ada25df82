# BLF-SMC gains tuned by scripts/tune.py: trial 120 of 200, score 4.30e-04 (objective funnel; the paper's gains: 0.549)
# on scenario case1, seed 0; 40 s per run; see results.md beside this file
# run: python3 scripts/run_sim.py --scenario case1 --params results/tune_case1/blf_smc.yaml
inner_loop:
  ros__parameters:
    law: blf_smc
    blf_smc.beta1: 457.29495900353095
    blf_smc.beta2: 694.5365362015183
    blf_smc.switching_gain: 0.4303882312795175
