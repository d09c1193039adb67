"""`normalize_inputs` of the off-policy core: the statistics follow what was recorded, every
algorithm acts and learns on normalised inputs, and a checkpoint carries the statistics."""

import dataclasses

import pytest
import torch

from samarl.algos.core.synthetic import SyntheticEnv
from samarl.algos.registry import make_algorithm
from samarl.env.spec import EXTRAS, EnvSpec

from stepping import collect

SPEC = EnvSpec(n_agents=3, obs_dim=4, state_dim=5, act_dim=2, n_scenes=4, episode_limit=6, extras=tuple(EXTRAS))
OFF_POLICY = ("maddpg", "matd3", "masac", "maac", "dsbm", "samarl_offpolicy")
SMALL = {"batch_size": 8, "buffer_size": 200, "hidden": [16], "normalize_inputs": True}


def _scaled_env(seed=0):
    """Inputs far from unit scale (means of hundreds), as the tracking task's distances are."""
    env = SyntheticEnv(SPEC, num_envs=4, seed=seed)
    step, reset = env.step, env.reset

    def scaled(result):
        return dataclasses.replace(result, obs=result.obs * 50.0 + 300.0, state=result.state * 20.0 - 100.0)

    env.step = lambda actions: scaled(step(actions))
    env.reset = lambda *a, **k: scaled(reset(*a, **k))
    return env


@pytest.mark.parametrize("name", OFF_POLICY)
def test_statistics_follow_the_recorded_inputs_and_batches_come_normalised(name):
    algo = make_algorithm(name, SPEC, SMALL, seed=0)
    env = _scaled_env()
    seen_obs, seen_state = [], []
    before = env.reset()
    for _ in range(12):
        actions = algo.act(before.obs, before.state, deterministic=False)
        after = env.step(actions)
        seen_obs.append(before.obs.reshape(-1, SPEC.obs_dim))
        seen_state.append(before.state)
        algo.record(before, actions, after)
        before = after
    obs = torch.cat(seen_obs).double()
    norm = algo.input_norm["obs"]
    torch.testing.assert_close(norm.mean, obs.mean(0))
    torch.testing.assert_close(norm.var, obs.var(0, unbiased=False))
    torch.testing.assert_close(algo.input_norm["state"].mean, torch.cat(seen_state).double().mean(0))
    batch = algo.sample()
    assert batch.obs.abs().mean() < 5.0 and batch.state.abs().mean() < 5.0  # raw inputs are ~300 and ~100
    raw = algo.buffer.gather(batch.index)
    torch.testing.assert_close(batch.next_obs, norm.normalize(raw.next_obs))
    metrics = algo.update()
    assert all(torch.isfinite(torch.tensor(v)) for v in metrics.values() if isinstance(v, float))


@pytest.mark.parametrize("name", ("matd3", "masac"))
def test_acting_sees_the_normalised_observation(name):
    algo = make_algorithm(name, SPEC, SMALL, seed=0)
    collect(algo, _scaled_env(), 5)
    obs = torch.randn(2, SPEC.n_agents, SPEC.obs_dim) * 50.0 + 300.0
    plain = make_algorithm(name, SPEC, {**SMALL, "normalize_inputs": False}, seed=0)
    plain.actor.load_state_dict(algo.actor.state_dict())
    expected = plain.act(algo.input_norm["obs"].normalize(obs), None, deterministic=True)
    torch.testing.assert_close(algo.act(obs, None, deterministic=True), expected)


def test_a_checkpoint_carries_the_statistics():
    algo = make_algorithm("matd3", SPEC, SMALL, seed=0)
    collect(algo, _scaled_env(), 6)
    state = algo.state_dict()
    fresh = make_algorithm("matd3", SPEC, SMALL, seed=0)
    fresh.load_state_dict(state)
    for key in ("obs", "state"):
        for buf in ("mean", "m2", "count"):
            assert torch.equal(getattr(fresh.input_norm[key], buf), getattr(algo.input_norm[key], buf))
    assert "input_norm" not in make_algorithm("matd3", SPEC, {**SMALL, "normalize_inputs": False}).state_dict()
