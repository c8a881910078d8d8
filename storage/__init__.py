"""The storage layer (installed as ``gcrl_hpo.storage``): Optuna storage URLs, the artifact store and the schema."""
