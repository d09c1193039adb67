"""Training runs, evaluation, sweeps and figures (docs/environment.md: Metrics)."""
