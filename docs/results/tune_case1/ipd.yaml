# iPD gains tuned by scripts/tune.py: trial 196 of 200, score 4.22e-04 (objective funnel; the paper's gains: 6.64e-03)
# on scenario case1, seed 0; 40 s per run; see results.md beside this file
# run: python3 scripts/run_sim.py --scenario case1 --params results/tune_case1/ipd.yaml
inner_loop:
  ros__parameters:
    law: ipd
    ipd.kp: 50707.91560435613
    ipd.kd: 78.89777984084898
