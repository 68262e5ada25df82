# BLF-SMC gains tuned by scripts/tune.py: trial 154 of 200, score 0.779 (objective funnel; the paper's gains: 2.31)
# on scenario case3, seeds 0, 1, 2, 3, 4, 5, 6, 7; 30 s per run; see results.md beside this file
# run: python3 scripts/run_sim.py --scenario case3 --params results/tune_case3_jr1/blf_smc.yaml
inner_loop:
  ros__parameters:
    law: blf_smc
    blf_smc.beta1: 235.21246185554173
    blf_smc.beta2: 17.323079716123164
    blf_smc.switching_gain: 17.356727687797868
