"""Every tensor an algorithm makes while it trains names its device (tests/conftest.py,
`deviceless_tensors`): what passes here cannot meet a GPU's batch as a stray CPU tensor.

The algorithm and the environments are built first (their modules and tables are made on the CPU
and moved, as torch modules are); collection, updates, evaluation and checkpoints run checked.
MA-A3C is not here: its workers share the model in CPU memory, so it is CPU only.
"""

from __future__ import annotations

import pytest

import samarl
from samarl.algos.core.base import OffPolicyAlgorithm
from samarl.algos.core.trainer import Trainer, TrainerConfig
from samarl.algos.registry import ALGORITHMS, make_algorithm
from samarl.experiments.train import tracking_evaluator

SMALL_REPLAY = {"batch_size": 32, "buffer_size": 1_000}  # a checkpoint holds the replay
OVERRIDES = {"mappo": {"rollout_length": 8, "ppo_epochs": 2}, "samarl": {"rollout_length": 8, "ppo_epochs": 2}}


@pytest.mark.parametrize("name", sorted(set(ALGORITHMS) - {"maa3c"}))
def test_training_makes_every_tensor_on_a_named_device(name, tmp_path, deviceless_tensors):
    scenario = {"episode.max_steps": 30}
    env = samarl.make_env("4v2-calm", num_envs=2, seed=0, autoreset=True, overrides=scenario)
    evaluate = tracking_evaluator(samarl.make_env("4v2-calm", num_envs=2, seed=9, overrides=scenario), seed=9)
    algo = make_algorithm(name, env.spec, OVERRIDES.get(name, SMALL_REPLAY), seed=0)
    on_policy = not isinstance(algo, OffPolicyAlgorithm)
    cfg = TrainerConfig(
        total_env_steps=160,
        num_envs=2,
        warmup_steps=0 if on_policy else 40,
        eval_interval=80,
        eval_episodes=2,
        checkpoint_interval=80,
        log_interval=40,
        run_dir=str(tmp_path),
        progress=False,
    )
    trainer = Trainer(cfg, algo, env, evaluate)
    with deviceless_tensors() as mode:
        summary = trainer.train()
    trainer.close()
    assert summary["env_steps"] >= 160
    assert not mode.found, f"{name}: tensors made without a device while training: {sorted(mode.found)}"
