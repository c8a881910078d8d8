"""The paper's analysis of stored landscapes: it reads the storage and never trains.

* :mod:`gcrl_hpo.analysis.loading` — reading a landscape out of the storage (the only module here that reads it);
* :mod:`gcrl_hpo.analysis.tables` — the eleven tables of the paper from loaded landscapes (``analyze``), one module per
  table family;
* :mod:`gcrl_hpo.analysis.landscape_figures`, :mod:`gcrl_hpo.analysis.diagnostic_figures` — matplotlib figures
  (:mod:`~gcrl_hpo.analysis.figure_common` what they share); :mod:`gcrl_hpo.analysis.report` — the report folder
  (:mod:`~gcrl_hpo.analysis.report_markdown` and :mod:`~gcrl_hpo.analysis.report_latex` render its tables);
* :mod:`gcrl_hpo.analysis.publish` — metrics, notes and figures into the phase studies for optuna-dashboard;
* :mod:`gcrl_hpo.analysis.export` — the tidy per-member results frame (``gcrl_hpo.load_results``, ``gcrl-hpo export``);
* :mod:`gcrl_hpo.analysis.diagnose` — the extraction diagnostics recomputed from stored checkpoints;
  :mod:`~gcrl_hpo.analysis.diagnose_report` runs ``gcrl-hpo diagnose``; :mod:`~gcrl_hpo.analysis.score_geometry` is
  the score-vs-distance artifact;
* :mod:`gcrl_hpo.analysis.tuning` — a tuning study's results; :mod:`~gcrl_hpo.analysis.tuning_tables` its display
  tables; :mod:`~gcrl_hpo.analysis.tuning_report` writes its report;
* :mod:`gcrl_hpo.analysis.synthetic` — synthetic stored landscapes for tests and benchmarks
  (:mod:`~gcrl_hpo.analysis.synthetic_values` their made-up values).

The formulas they apply are pure functions in :mod:`gcrl_hpo.metrics`.
"""
