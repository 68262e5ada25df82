# iPD gains tuned by scripts/tune.py: trial 193 of 200, score 0.853 (objective funnel; the paper's gains: 2.93)
# on scenario case3, seeds 0, 1, 2, 3, 4, 5, 6, 7; 30 s per run; see results.md beside this file
# run: python3 scripts/run_sim.py --scenario case3 --params results/tune_case3_jr1/ipd.yaml
inner_loop:
  ros__parameters:
    law: ipd
    ipd.kp: 87184.19509080696
    ipd.kd: 64.83038845717154
