# BLF-SMC gains tuned by scripts/tune.py: trial 24 of 40, score 4.99e-04 (objective funnel; the paper's gains: 0.549)
# on scenario case1, seed 0; 40 s per run; see results.md beside this file
# run: python3 scripts/run_sim.py --scenario case1 --params results/tune_case1/blf_smc.yaml
inner_loop:
  ros__parameters:
    law: blf_smc
    blf_smc.beta1: 280.8197552091837
    blf_smc.beta2: 665.6208017399359
    blf_smc.switching_gain: 1.1101603833110631
