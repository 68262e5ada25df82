"""ULPES-Sim's benchmarks and the per-step budget: one module a benchmark, each with a
``main(argv)`` that ``scripts/bench.py`` calls by subcommand (:mod:`ulpes_bench.cli`), and the
README's tables of figures made from their JSON (:mod:`ulpes_bench.results_docs`).

On the experiments' floor: it may import every package below it; nothing imports it."""
