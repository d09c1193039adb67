"""MA-A3C: real asynchronous worker processes on a shared model, the n-step return, the step
budget, the trainer's drive, checkpoints."""

import functools
import json
import math
import os
import types

import pytest
import torch

from samarl.algos.core.algorithm import SelfCollecting
from samarl.algos.core.synthetic import SyntheticEnv
from samarl.algos.core.trainer import Trainer, TrainerConfig
from samarl.algos.maa3c import MAA3C, n_step_returns
from samarl.algos.registry import algorithm_config, make_algorithm
from samarl.env.spec import EXTRAS, EnvSpec

SPEC = EnvSpec(n_agents=3, obs_dim=6, state_dim=10, act_dim=2, n_scenes=4, episode_limit=5, extras=tuple(EXTRAS))
SMALL = {"hidden": [32, 32], "n_steps": 5, "num_workers": 2, "steps_per_update": 400}
FACTORY = functools.partial(SyntheticEnv, SPEC, 2)  # picklable: env_factory(seed=s)


@pytest.fixture
def algo():
    algo = MAA3C(SPEC, algorithm_config("maa3c", SMALL), seed=0, env_factory=FACTORY)
    yield algo
    algo.close()


def test_registered_with_its_toml_and_one_worker_per_core_by_default():
    cfg = algorithm_config("maa3c")
    assert cfg.n_steps == 5 and cfg.num_workers == 0 and cfg.hidden == (64, 64)
    algo = make_algorithm("maa3c", SPEC)
    assert algo.num_workers == len(os.sched_getaffinity(0))
    assert isinstance(algo, SelfCollecting) and algo.processes == []  # no worker before training


def test_one_update_changes_the_shared_parameters_and_reports_finite_losses(algo):
    actor0 = [p.clone() for p in algo.actor.parameters()]
    critic0 = [p.clone() for p in algo.critic.parameters()]
    metrics = algo.update()
    assert set(metrics) >= {"policy_loss", "value_loss", "entropy", "grad_norm"}
    assert all(math.isfinite(v) for v in metrics.values())
    assert all(not torch.equal(a, b) for a, b in zip(actor0, algo.actor.parameters()))
    assert all(not torch.equal(a, b) for a, b in zip(critic0, algo.critic.parameters()))
    assert algo.updates == sum(w["updates"] for w in algo.last_workers) > 0


def test_two_worker_processes_run_at_the_same_time_and_both_change_the_shared_parameters(algo):
    algo.update()
    algo.update()  # the second call: both workers are warm
    workers = algo.last_workers
    pids = {w["pid"] for w in workers}
    assert len(workers) == 2 and len(pids) == 2 and os.getpid() not in pids
    assert all(p.is_alive() for p in algo.processes)
    for w in workers:
        assert w["updates"] > 0 and w["param_change"] > 0.0  # its own optimiser steps moved the shared model
    assert max(w["started"] for w in workers) < min(w["finished"] for w in workers)  # overlapping in time


def test_collect_counts_every_worker_step_and_overshoots_by_less_than_one_segment(algo):
    segment = SMALL["n_steps"] * 2  # n_steps x the factory's 2 environments
    first = algo.collect(None, 203)
    assert 203 <= first.env_steps < 203 + segment
    assert first.env_steps == sum(w["env_steps"] for w in algo.last_workers) == algo.env_steps.value
    assert first.episodes and all(e["length"] <= SPEC.episode_limit for e in first.episodes)
    second = algo.collect(None, 100)
    assert 100 <= second.env_steps < 100 + segment
    assert algo.env_steps.value == first.env_steps + second.env_steps


def test_n_step_return_matches_a_hand_computed_example():
    """gamma 0.9, rewards (1, 2, 3), V(x_3) = 4: R_2 = 3 + 3.6 = 6.6, R_1 = 2 + 0.9*6.6 = 7.94,
    R_0 = 1 + 0.9*7.94 = 8.146; with a termination at step 1: R_1 = 2, R_0 = 1 + 1.8 = 2.8."""
    cfg = algorithm_config("maa3c", {"gamma": 0.9, "value_input": "state"})

    # V read off the state, the first feature of the value input [x, e_i]
    critic = types.SimpleNamespace(forward_agents=lambda x: x.concatenated()[..., :1])

    values = torch.full((3, 1, 1), 9.0)  # V(x_0..x_2): they cancel out of an n-step return
    rollout = {
        "reward": torch.tensor([1.0, 2.0, 3.0]).view(3, 1, 1),
        "next_obs": torch.zeros(3, 1, 1, 1),
        "next_state": torch.tensor([9.0, 9.0, 4.0]).view(3, 1, 1),  # V(x_1), V(x_2), V(x_3) = 4
        "terminated": torch.zeros(3, 1, dtype=torch.bool),
        "truncated": torch.zeros(3, 1, dtype=torch.bool),
    }
    assert torch.allclose(n_step_returns(critic, rollout, values, cfg).flatten(), torch.tensor([8.146, 7.94, 6.6]))
    rollout["terminated"][1] = True
    assert torch.allclose(n_step_returns(critic, rollout, values, cfg).flatten(), torch.tensor([2.8, 2.0, 6.6]))


def test_save_then_load_gives_identical_actions(algo):
    algo.update()
    obs = torch.randn(4, 3, 6)
    restored = MAA3C(SPEC, algorithm_config("maa3c", SMALL), seed=5, env_factory=FACTORY)
    restored.load_state_dict(algo.state_dict())
    assert torch.equal(algo.act(obs, None, deterministic=True), restored.act(obs, None, deterministic=True))
    assert torch.equal(algo.act(obs, None, deterministic=False), restored.act(obs, None, deterministic=False))
    # the optimiser's moments are back in shared memory, so restarted workers keep using them
    assert all(v.is_shared() for s in restored.optimizer.state.values() for v in s.values())
    assert restored.env_steps.value == algo.env_steps.value
    restored.update()
    restored.close()


def test_normalisers_are_shared_merged_by_every_worker_and_checkpointed():
    """With the tracking task's normalisation the workers merge every step they take into the
    shared statistics (the count is every worker step's rows), `act` reads them, and a checkpoint
    restores them into shared memory."""
    config = algorithm_config("maa3c", {**SMALL, "normalize_observations": True, "normalize_rewards": True})
    algo = MAA3C(SPEC, config, seed=0, env_factory=FACTORY)
    try:
        metrics = algo.update()
        assert all(math.isfinite(v) for v in metrics.values())
        steps = algo.env_steps.value  # environment steps: worlds x time steps, summed over workers
        assert algo.scaling.obs.count.item() == steps * SPEC.n_agents
        assert algo.scaling.state.count.item() == steps
        assert algo.scaling.returns.count.item() == steps * SPEC.n_agents
        assert algo.scaling.obs.var.min() > 0 and algo.scaling.returns.var.item() > 0
        obs = torch.randn(4, 3, 6)
        raw = MAA3C(SPEC, algorithm_config("maa3c", SMALL), seed=0, env_factory=FACTORY)
        raw.load_state_dict(algo.state_dict())  # the same networks, read without normalisation
        assert not torch.equal(algo.act(obs, None, deterministic=True), raw.act(obs, None, deterministic=True))
        restored = MAA3C(SPEC, config, seed=5, env_factory=FACTORY)
        restored.load_state_dict(algo.state_dict())
        assert all(b.is_shared() for b in restored.scaling.buffers())
        assert torch.equal(algo.act(obs, None, deterministic=True), restored.act(obs, None, deterministic=True))
    finally:
        algo.close()


def test_a_checkpoint_without_normalisers_loads(algo):
    """Checkpoints written before the normalisers existed (runs without them) still load."""
    state = algo.state_dict()
    del state["modules"]["scaling"]
    restored = MAA3C(SPEC, algorithm_config("maa3c", SMALL), seed=5, env_factory=FACTORY)
    restored.load_state_dict(state)
    obs = torch.randn(4, 3, 6)
    assert torch.equal(algo.act(obs, None, deterministic=True), restored.act(obs, None, deterministic=True))


def test_the_trainer_counts_worker_steps_toward_its_budget_and_logs_their_episodes(tmp_path):
    env = SyntheticEnv(SPEC, num_envs=2, seed=0)
    algo = MAA3C(SPEC, algorithm_config("maa3c", SMALL), seed=0)  # no factory: workers copy the trainer's env
    cfg = TrainerConfig(
        total_env_steps=600,
        num_envs=2,
        eval_interval=300,
        checkpoint_interval=0,
        log_interval=100,
        run_dir=str(tmp_path),
        progress=False,
    )
    evaluations = []
    trainer = Trainer(cfg, algo, env, evaluate=lambda a, n: evaluations.append(a.updates) or {"updates": a.updates})
    try:
        summary = trainer.train()
    finally:
        trainer.close()
        algo.close()
    segment = SMALL["n_steps"] * 2
    assert 600 <= summary["env_steps"] < 600 + segment
    assert summary["env_steps"] == algo.env_steps.value and summary["updates"] == algo.updates > 0
    assert len(evaluations) == 2 and 0 < evaluations[0] < evaluations[1]
    episodes = [json.loads(line) for line in (tmp_path / "episodes.jsonl").read_text().splitlines()]
    assert len(episodes) == summary["episodes"] > 0


ORPHAN_SCRIPT = """
import functools, sys
from samarl.algos.core.synthetic import SyntheticEnv
from samarl.algos.maa3c import MAA3C
from samarl.algos.registry import algorithm_config
from samarl.env.spec import EXTRAS, EnvSpec
spec = EnvSpec(n_agents=3, obs_dim=6, state_dim=10, act_dim=2, n_scenes=4, episode_limit=5, extras=tuple(EXTRAS))
algo = MAA3C(spec, algorithm_config("maa3c", {"hidden": [8], "num_workers": 2}), seed=0,
             env_factory=functools.partial(SyntheticEnv, spec, 2))
algo.update()  # both workers up and warm
print(*(p.pid for p in algo.processes), flush=True)
algo.collect(None, 10**12)  # killed while the workers are in the middle of their segments
"""


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="reads process states from /proc")
def test_workers_end_when_the_trainer_is_killed(process_running):
    import signal
    import subprocess
    import sys
    import time

    proc = subprocess.Popen([sys.executable, "-c", ORPHAN_SCRIPT], stdout=subprocess.PIPE, text=True)
    try:
        pids = [int(x) for x in proc.stdout.readline().split()]
        assert len(pids) == 2 and all(process_running(pid) for pid in pids)
        time.sleep(0.5)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        deadline = time.monotonic() + 20.0
        while any(process_running(pid) for pid in pids) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not any(process_running(pid) for pid in pids)
    finally:
        proc.kill()
