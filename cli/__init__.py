"""The Typer command-line application (installed as ``gcrl_hpo.cli``)."""
