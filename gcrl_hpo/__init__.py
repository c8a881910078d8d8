"""gcrl-hpo: trainability landscapes for offline goal-conditioned RL as Optuna studies."""

__version__ = "0.1.0"
