"""Perception layer: sonar models, target tracking filter, ego-motion (docs/environment.md: Perception)."""
