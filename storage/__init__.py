"""The storage layer (installed as ``gcrl_hpo.storage``): Optuna storage URLs, the artifact store and the schema.

Everything a later command or another machine needs lives in the storage (``storage/SCHEMA.md`` documents it):

* :mod:`gcrl_hpo.storage.urls`: ``resolve_storage_url`` (``--storage`` > ``$GCRL_HPO_STORAGE`` > the SQLite file
  ``gcrl-hpo-data/gcrl_hpo.db``), ``resolve_artifact_uri`` (``--artifacts`` > ``$GCRL_HPO_ARTIFACTS`` >
  ``gcrl-hpo-data/artifacts``; ``storage/gcrl_hpo.db`` / ``storage/artifacts`` where only they exist),
  ``mask_password``, ``storage_kind``.
* :mod:`gcrl_hpo.storage.rdb`: ``open_storage`` (a checked, heartbeat-enabled ``optuna.storages.RDBStorage``;
  ``StorageUnreachableError``).
* :mod:`gcrl_hpo.storage.trial_queue`: the multi-worker trial queue, ``claim_waiting_trials``, ``release_trials``.
* :mod:`gcrl_hpo.storage.heartbeats`: ``HeartbeatThread``, ``record_heartbeats``, ``fail_stale`` (and the retry of a
  stale trial, ``RetryStaleTrial``); :mod:`gcrl_hpo.storage.trial_copies`: what a retry or release copy carries.
* :mod:`gcrl_hpo.storage.artifacts`: ``open_artifact_store`` (a folder or ``s3://``), ``upload_bytes`` and
  ``download_bytes`` (sha256-verified; ``ArtifactError``).
* :mod:`gcrl_hpo.storage.schema`: the study and trial attribute keys, typed records and writers, and the readers
  analysis uses: ``read_landscape``, ``list_landscapes``, ``completed_configs``.
* :mod:`gcrl_hpo.storage.frames`: ``phase_table``, ``member_table`` (the only module here that imports pandas).
* :mod:`gcrl_hpo.storage.raw_arrays`: the codec of a trial's raw diagnostic arrays artifact.

The submodules are imported on demand (``from gcrl_hpo.storage.rdb import open_storage``), so resolving a URL does not
import pandas or Optuna.
"""
