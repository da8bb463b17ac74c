"""What the benchmark scripts of ``benchmarks/`` share (not runnable on their own).

LASA benchmark: ``lasa_tasks`` (conditions, estimators, the grid, one task),
``lasa_rollouts`` (rollout measures), ``lasa_cache`` (the fit cache and its
code key), ``lasa_runner`` (local or dask execution, progress), ``lasa_stats``
(paired tests, the paper's claims), ``lasa_summary`` (CSV, summary.md),
``lasa_figures``. Sequences: ``recorded_chains`` (chains built independently of
``make_lasa_sequence``), ``sequence_baselines`` (hmmlearn's GaussianHMM).
Peers: ``peer_protocol`` (the LASA protocol both peer scripts run).

The scripts import ``common.<module>``: run as ``python benchmarks/<script>.py``, a
script's folder is first on ``sys.path``; the tests have ``benchmarks/`` on theirs
(pytest's ``pythonpath``). The two LASA peer scripts in ``peers/`` put ``benchmarks/``
there themselves (they run from that folder, next to the peers' own checkouts).
"""
