# iPD gains tuned by scripts/tune.py: trial 12 of 16, score 1.42 (objective funnel; the paper's gains: 2.91)
# on scenario case3, seed 0; 30 s per run; see results.md beside this file
# run: python3 scripts/run_sim.py --scenario case3 --params results/tune_case3/ipd.yaml
inner_loop:
  ros__parameters:
    law: ipd
    ipd.kp: 94567.54757276908
    ipd.kd: 119.50377456868529
