"""The extra packet loss of `network.loss` (robustness studies): uniform and in deaf spells, from a
generator of its own, and nothing drawn or changed when it is off."""

from __future__ import annotations

import pytest
import torch

import samarl
from samarl.comms.channel import step_two_state, two_state_rates
from samarl.env.config import ConfigError, load_config


def _run(overrides: dict, steps: int = 60, seed: int = 3):
    """16 worlds of idle AUVs for `steps` steps: (env, delivery ratio of every reception tried,
    the share of deaf receivers at every step)."""
    env = samarl.make_env("4v2-calm", num_envs=16, seed=seed, overrides=overrides)
    env.reset()
    deaf = []
    for _ in range(steps):
        env.step(torch.zeros(16, env.n_agents, 3))
        if env.network.state.deaf is not None:
            deaf.append(env.network.state.deaf.float().mean().item())
    tally = env.network.state.tally.sum(0)  # [classes, columns]
    return env, float(tally[:, 2].sum() / tally[:, 1].sum()), deaf


def test_uniform_loss_removes_that_share_of_the_receptions():
    _, nominal, _ = _run({})
    _, lossy, _ = _run({"network.loss.uniform": 0.5})
    assert lossy == pytest.approx(0.5 * nominal, abs=0.04)


def test_receivers_are_deaf_for_the_burst_share_of_the_time_in_spells():
    p_gb, p_bg = two_state_rates(0.3, 12.0)
    assert p_gb / (p_gb + p_bg) == pytest.approx(0.3)  # the chain's stationary share
    gen = torch.Generator().manual_seed(0)
    bad = torch.rand(20_000, generator=gen) < 0.3
    share = []
    for _ in range(200):
        bad = step_two_state(bad, p_gb, p_bg, gen)
        share.append(bad.float().mean().item())
    assert sum(share) / len(share) == pytest.approx(0.3, abs=0.01)
    env, ratio, deaf = _run({"network.loss.burst": 0.3}, steps=120)
    assert sum(deaf) / len(deaf) == pytest.approx(0.3, abs=0.06)
    _, nominal, _ = _run({}, steps=120)
    assert ratio == pytest.approx(0.7 * nominal, abs=0.08)


def test_without_loss_nothing_is_drawn_and_the_worlds_are_unchanged():
    a, ratio_a, deaf_a = _run({})
    b, ratio_b, _ = _run({"network.loss.uniform": 0.0, "network.loss.burst": 0.0})
    assert a.network.loss_generator is None and not deaf_a
    assert ratio_a == ratio_b
    assert torch.equal(a.worlds.auv.pos, b.worlds.auv.pos) and torch.equal(a.worlds.targets.pos, b.worlds.targets.pos)


def test_the_loss_draws_do_not_move_the_worlds_own_random_stream():
    # Same actions (zero), so the targets' motion, drawn from the world's generator, is the same
    # with and without the loss: the loss has a generator of its own.
    a, _, _ = _run({})
    b, _, _ = _run({"network.loss.uniform": 0.3})
    assert torch.equal(a.worlds.targets.pos, b.worlds.targets.pos)


def test_a_checkpointed_lossy_world_continues_exactly():
    env = samarl.make_env(
        "4v2-calm", num_envs=4, seed=5, overrides={"network.loss.burst": 0.3, "network.loss.uniform": 0.2}
    )
    env.reset()
    act = torch.zeros(4, env.n_agents, 3)
    for _ in range(10):
        env.step(act)
    state = env.state_dict()
    first = [env.step(act).info["roles"].clone() for _ in range(12)]
    after = (env.network.state.deaf.clone(), env.network.state.tally.clone())
    env.load_state_dict(state)
    again = [env.step(act).info["roles"].clone() for _ in range(12)]
    assert all(torch.equal(x, y) for x, y in zip(first, again))
    assert torch.equal(after[0], env.network.state.deaf) and torch.equal(after[1], env.network.state.tally)


def test_loss_is_refused_on_the_ideal_network_and_out_of_range():
    with pytest.raises(ConfigError, match="network.loss.*kind='acoustic'"):
        load_config("4v2-calm", {"network.kind": "ideal", "network.loss.uniform": 0.1})
    with pytest.raises(ConfigError, match="uniform"):
        load_config("4v2-calm", {"network.loss.uniform": 1.0})
    with pytest.raises(ConfigError, match="burst_mean_cycles"):
        load_config("4v2-calm", {"network.loss.burst": 0.1, "network.loss.burst_mean_cycles": 0.5})
