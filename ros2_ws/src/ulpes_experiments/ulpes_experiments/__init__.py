"""Studies on the ULPES-Sim graph, run as Ray tasks (a local instance or a cluster).

- :mod:`.names`: the scenario parameters the studies vary (one table: renames go there);
- :mod:`.variants`: scenario files, variants (overrides per node), content hashes, run names;
- :mod:`.runner`: one run of the graph (``scripts/run_sim.py``): the run spec and its reuse key,
  timeout, retry of an incomplete recording, outcome classification;
- :mod:`.engine`: Ray: connect (local or by address), graph slots per node, submit a study's
  runs as tasks, progress, Ctrl-C cancellation;
- :mod:`.metrics`, :mod:`.stats`, :mod:`.tables`: the studies' metrics (funnel use, transient
  windows, TDE margin), statistics over runs, markdown tables;
- the studies: :mod:`.compare`, :mod:`.sweep`, :mod:`.handover`, :mod:`.montecarlo`,
  :mod:`.jr_study`, :mod:`.delay_study`, :mod:`.tune` (with :mod:`.objective` and
  :mod:`.tune_report`: every law's declared gains tuned on the same budget)
  (``scripts/<name>.py`` are their command lines).
"""
