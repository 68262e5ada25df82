# iPD gains tuned by scripts/tune.py: trial 0 of 16, score 0.0727 (objective funnel; the paper's gains: 0.0727)
# on scenario case3, seed 0; 30 s per run; see results.md beside this file
# run: python3 scripts/run_sim.py --scenario case3 --params results/tune_case3_jr0.5/ipd.yaml
inner_loop:
  ros__parameters:
    law: ipd
    ipd.kp: 4000.0
    ipd.kd: 50.0
