"""The main job's training budget, in a module light enough for the command line to read."""

DEMO_ALGO = "samarl"
DEMO_STEPS = 2_621_440
"""Environment steps per seed: 80 rollouts of 32 steps of 1024 worlds, 6,554 episodes of 400 steps."""
DEMO_NUM_ENVS = 1024
"""Worlds stepped together per seed (docs/learning.md)."""
DEMO_SEEDS = (0, 1)
