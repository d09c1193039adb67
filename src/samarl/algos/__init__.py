"""Decision layer: SA-MARL and the baselines on one shared core (docs/sa-marl.md, docs/baselines.md)."""
