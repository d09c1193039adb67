"""n-step returns: the window's rows against a per-world loop, the gamma^m bootstrap, checkpoints."""

import pytest
import torch

from samarl.algos.core.replay import NStepWindow, ReplayBuffer, transition_fields
from samarl.algos.core.synthetic import SyntheticEnv
from samarl.algos.registry import make_algorithm
from samarl.env.config import ConfigError
from samarl.env.spec import EXTRAS, EnvSpec

SPEC = EnvSpec(n_agents=3, obs_dim=4, state_dim=5, act_dim=2, n_scenes=4, episode_limit=4, extras=tuple(EXTRAS))
SMALL = {"batch_size": 8, "buffer_size": 500, "hidden": [16], "n_step": 3}


def _one_step_fields(env, steps, seed=0):
    gen = torch.Generator().manual_seed(seed)
    before = env.reset()
    out = []
    for _ in range(steps):
        actions = torch.rand(env.num_envs, SPEC.n_agents, SPEC.act_dim, generator=gen) * 2 - 1
        after = env.step(actions)
        out.append(transition_fields(before, actions, after, SPEC.extras))
        before = after
    return out


def _reference_row(fields, t, b, n, gamma):
    """The n-step row of world b starting at step t, summed step by step."""
    rewards = {name: torch.zeros(SPEC.n_agents) for name in ("reward", "reward_scene", "reward_general")}
    for k in range(n):
        f = fields[t + k]
        for name in rewards:
            rewards[name] += gamma**k * f[name][b]
        if f["terminated"][b] or f["truncated"][b]:
            break
    return rewards, fields[t + k], k + 1


def test_window_rows_sum_discounted_rewards_and_stop_where_the_episode_ends():
    n, gamma = 3, 0.9
    env = SyntheticEnv(SPEC, num_envs=5, terminate_prob=0.2)
    fields = _one_step_fields(env, 30)
    window = NStepWindow(n, gamma, SPEC.extras)
    rows = [window.push(f) for f in fields]
    assert all(r is None for r in rows[: n - 1])
    short = 0
    for t, row in enumerate(rows[n - 1 :]):
        for b in range(env.num_envs):
            rewards, last, m = _reference_row(fields, t, b, n, gamma)
            short += m < n
            assert int(row["steps"][b]) == m
            for name, value in rewards.items():
                torch.testing.assert_close(row[name][b], value)
            for name in ("obs", "state", "actions", "scene", "topology", "reception"):
                assert torch.equal(row[name][b], fields[t][name][b]), name
            for name in ("next_obs", "next_state", "terminated", "truncated", "next_topology", "next_reception"):
                assert torch.equal(row[name][b], last[name][b]), name
    assert short > 0  # episode ends did fall inside windows


def test_a_window_of_one_step_is_refused():
    with pytest.raises(ValueError, match="n >= 2"):
        NStepWindow(1, 0.99)


def test_the_target_bootstraps_with_gamma_to_the_steps_summed():
    algo = make_algorithm("matd3", SPEC, {**SMALL, "gamma": 0.9})
    env = SyntheticEnv(SPEC, num_envs=2)
    batch = ReplayBuffer(SPEC, capacity=10)
    for f in _one_step_fields(env, 3):
        batch.add_fields(f)
    sample = batch.gather(torch.arange(3))
    sample.steps = torch.tensor([1, 2, 3])
    sample.terminated = torch.tensor([False, False, True])
    torch.testing.assert_close(algo.bootstrap_discount(sample), torch.tensor([[0.9], [0.81], [0.0]]))


@pytest.mark.parametrize("name", ["maddpg", "matd3", "masac", "maac", "samarl_offpolicy"])
def test_off_policy_algorithms_store_n_step_rows_and_learn_from_them(name):
    env = SyntheticEnv(SPEC, num_envs=4)
    algo = make_algorithm(name, SPEC, SMALL)
    before = env.reset()
    for step in range(6):
        actions = algo.act(before.obs, before.state, deterministic=False)
        after = env.step(actions)
        algo.record(before, actions, after)
        before = after
        assert len(algo.buffer) == 4 * max(0, step - 1)  # each row lands n - 1 = 2 steps late
    assert int(algo.buffer.storage["steps"][: len(algo.buffer)].max()) == 3
    metrics = algo.update()
    assert all(torch.isfinite(torch.tensor(v)) for v in metrics.values() if isinstance(v, float))


def test_dsbm_refuses_n_step_returns():
    with pytest.raises(ConfigError, match="n_step"):
        make_algorithm("dsbm", SPEC, {"n_step": 2})


def test_checkpoint_keeps_the_pending_window_and_restart_forgets_it():
    env = SyntheticEnv(SPEC, num_envs=2)
    algo = make_algorithm("matd3", SPEC, SMALL)
    before = env.reset()
    steps = []
    for _ in range(4):
        actions = torch.zeros(2, SPEC.n_agents, SPEC.act_dim)
        after = env.step(actions)
        steps.append((before, actions, after))
        before = after
    for s in steps[:2]:
        algo.record(*s)
    clone = make_algorithm("matd3", SPEC, SMALL, seed=5)
    clone.load_state_dict(algo.state_dict())
    for s in steps[2:]:
        algo.record(*s)
        clone.record(*s)
    assert len(clone.buffer) == len(algo.buffer) == 4
    for name, t in algo.buffer.storage.items():
        assert torch.equal(clone.buffer.storage[name][:4], t[:4]), name
    clone.restart_episodes()
    clone.record(*steps[0])
    assert len(clone.buffer) == 4  # the window starts empty again: no row spans the restart


def test_a_checkpoint_from_before_n_step_returns_loads_as_one_step_rows():
    env = SyntheticEnv(SPEC, num_envs=2)
    buf = ReplayBuffer(SPEC, capacity=10)
    for f in _one_step_fields(env, 2):
        buf.add_fields(f)
    state = buf.state_dict()
    del state["storage"]["steps"]
    fresh = ReplayBuffer(SPEC, capacity=10)
    fresh.load_state_dict(state)
    assert torch.equal(fresh.storage["steps"][:4], torch.ones(4, dtype=torch.long))
