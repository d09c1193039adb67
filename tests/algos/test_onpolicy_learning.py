"""Slow: SA-MARL on the batched on-policy core learns to track on 4v2-calm in a short run; MAPPO on
the same core, with the authors' MPE settings, learns simple_spread.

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
    summary = train(
        "samarl",
        "4v2-calm",
        seed=0,
        run_dir=tmp_path / "run",
        total_env_steps=steps,
        num_envs=256,
        eval_episodes=20,
        trainer_overrides={"eval_interval": 0, "checkpoint_interval": 0},
        progress=False,
    )
    trained = summary["last_eval"]["accuracy_mean"]
    env = TrackingEnv(resolve_config("4v2-calm"), num_envs=20, seed=EVAL_SEED_OFFSET)
    still, _ = run_episodes(env, lambda obs: torch.zeros(*obs.shape[:-1], 3), seed=EVAL_SEED_OFFSET)
    assert still["accuracy"].mean() < 0.05
    # measured on this machine: 0.677 after training, 0.022 standing still (5 min with the test)
    assert trained > 0.3, (trained, still["accuracy"].mean())


class _Uniform:
    def __init__(self, act_dim):
        self.act_dim, self.generator = act_dim, torch.Generator().manual_seed(0)

    def act(self, obs, state, *, deterministic):
        return torch.rand(*obs.shape[:-1], self.act_dim, generator=self.generator) * 2 - 1


@pytest.mark.slow
def test_mappo_with_the_authors_mpe_settings_beats_the_random_policy_on_simple_spread(tmp_path):
    from samarl.algos.core.trainer import Trainer, TrainerConfig, evaluate_returns
    from samarl.algos.registry import make_algorithm
    from samarl.env.mpe import make_mpe_env
    from samarl.experiments.mpe_check import PAPER_SETTINGS

    env = make_mpe_env("simple_spread_v3", num_envs=32, seed=0)
    eval_env = make_mpe_env("simple_spread_v3", num_envs=10, seed=10_000)
    algo = make_algorithm("mappo", env.spec, PAPER_SETTINGS["mappo"], seed=0)
    cfg = TrainerConfig(
        total_env_steps=60_000,
        num_envs=32,
        warmup_steps=0,
        eval_interval=0,
        checkpoint_interval=0,
        seed=0,
        run_dir=str(tmp_path),
        progress=False,
    )
    trainer = Trainer(cfg, algo, env)
    trainer.train()
    trainer.close()
    trained = evaluate_returns(eval_env, algo, 100, seed=10_000)["return_mean"]
    random = evaluate_returns(eval_env, _Uniform(2), 100, seed=10_000)["return_mean"]
    # the former implementation measured about -19 against -25 per agent and episode at this budget
    assert trained > random + 4.0, (trained, random)
