"""Slow: SA-MARL on the batched on-policy core learns to track on 4v2-calm in a short run.

The bar is accuracy, not return, and standing still cannot pass it: the AUVs start 100-300 m
from their targets and the hit band is 22.5-37.5 m, so standing still scores 0 (measured below
on the same worlds)."""

import pytest
import torch

from samarl.experiments.evaluate import run_episodes
from samarl.experiments.train import EVAL_SEED_OFFSET, train
from samarl.env.factory import resolve_config
from samarl.env.tracking_env import TrackingEnv


@pytest.mark.slow
def test_samarl_learns_to_close_in_and_track_4v2_calm(tmp_path):
    steps = 786_432  # 96 rollouts of 32 steps of 256 worlds
    summary = train("samarl", "4v2-calm", seed=0, run_dir=tmp_path / "run", total_env_steps=steps, num_envs=256,
                    eval_episodes=20, trainer_overrides={"eval_interval": 0, "checkpoint_interval": 0}, progress=False)
    trained = summary["last_eval"]["accuracy_mean"]
    env = TrackingEnv(resolve_config("4v2-calm"), num_envs=20, seed=EVAL_SEED_OFFSET)
    still, _ = run_episodes(env, lambda obs: torch.zeros(*obs.shape[:-1], 3), seed=EVAL_SEED_OFFSET)
    assert still["accuracy"].mean() < 0.05
    assert trained > 0.3, trained
