"""The main job's training budget, in a module light enough for the command line to read."""

DEMO_ALGO = "samarl"
DEMO_STEPS = 2_097_152
"""Environment steps per seed: 256 rollouts of 32 steps of 256 worlds, 5,243 episodes of 400 steps."""
DEMO_NUM_ENVS = 256
"""Worlds stepped together per seed (docs/learning.md)."""
DEMO_SEEDS = (0, 1)
