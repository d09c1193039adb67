"""MAAC: the attention critic over the other agents' (o, a), soft actors, continuous actions."""

import math

import pytest
import torch

from samarl.algos.maac import MAAC
from samarl.algos.registry import algorithm_config, make_algorithm
from samarl.env.config import ConfigError
from test_maddpg import SMALL, SPEC, filled

SMALL_ATTENTION = {**SMALL, "embed_dim": 16, "n_heads": 2, "head_hidden": [16]}


def snapshot(module):
    return [p.detach().clone() for p in module.parameters()]


def critic_inputs(batch=5, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(batch, 3, 6, generator=g), torch.rand(batch, 3, 2, generator=g) * 2 - 1


def test_one_update_changes_actor_critic_and_both_targets_and_reports_finite_losses():
    algo, _ = filled("maac", overrides=SMALL_ATTENTION)
    assert isinstance(algo, MAAC)
    before = {name: snapshot(getattr(algo, name)) for name in ("actor", "critic", "actor_target", "critic_target")}
    metrics = algo.update()
    assert set(metrics) >= {"critic_loss", "actor_loss", "entropy", "q_mean"}
    assert all(math.isfinite(v) for v in metrics.values())
    for name, params in before.items():
        assert all(not torch.equal(a, b) for a, b in zip(params, getattr(algo, name).parameters())), name


def test_attention_respects_the_topology_mask():
    """Agent 0 does not hear agent 2: nothing about agent 2 can change Q_0; agent 1 hears it."""
    algo = make_algorithm("maac", SPEC, SMALL_ATTENTION)
    obs, actions = critic_inputs()
    topology = torch.ones(5, 3, 3, dtype=torch.bool)
    topology[:, 0, 2] = False
    obs2, actions2 = obs.clone(), actions.clone()
    obs2[:, 2] += 1.0
    actions2[:, 2] = -actions2[:, 2]
    with torch.no_grad():
        q, q2 = algo.critic(obs, actions, topology), algo.critic(obs2, actions2, topology)
    assert torch.allclose(q[:, 0], q2[:, 0], rtol=0.0, atol=1e-7)
    assert not torch.allclose(q[:, 1], q2[:, 1], atol=1e-4)
    assert not torch.allclose(q[:, 2], q2[:, 2], atol=1e-4)  # its own (o, a) still counts


def test_an_agent_that_hears_nobody_is_valued_from_its_own_observation_and_action_alone():
    algo = make_algorithm("maac", SPEC, SMALL_ATTENTION)
    obs, actions = critic_inputs()
    alone = torch.eye(3, dtype=torch.bool).expand(5, 3, 3)
    obs2 = obs.clone()
    obs2[:, 1:] = torch.randn(5, 2, 6)
    with torch.no_grad():
        assert torch.allclose(
            algo.critic(obs, actions, alone)[:, 0], algo.critic(obs2, actions, alone)[:, 0], atol=1e-7
        )


def test_policy_gradient_reaches_each_agent_through_its_own_action_only():
    """With `others_actions` detached, dQ_i/da_j = 0 for j != i; without, the others count."""
    algo = make_algorithm("maac", SPEC, SMALL_ATTENTION)
    obs, actions = critic_inputs()
    topology = torch.ones(5, 3, 3, dtype=torch.bool)
    for others, expect_cross in ((True, False), (False, True)):
        a = actions.clone().requires_grad_()
        q = algo.critic(obs, a, topology, others_actions=a.detach() if others else None)
        (grad,) = torch.autograd.grad(q[:, 0].sum(), a)
        assert grad[:, 0].abs().sum() > 0
        assert (grad[:, 1:].abs().sum() > 0) == expect_cross
    q_split = algo.critic(obs, actions, topology, others_actions=actions)
    assert torch.allclose(q_split, algo.critic(obs, actions, topology), atol=1e-6)  # same value either way


def test_td_target_is_the_soft_backup_of_the_target_networks_cut_at_termination():
    algo, _ = filled("maac", overrides=SMALL_ATTENTION)
    batch = algo.sample()
    batch.terminated[:4] = True
    gen_state = algo.generator.get_state()
    y = algo.td_target(batch)
    algo.generator.set_state(gen_state)
    with torch.no_grad():
        a_next, logp_next = algo.policy(algo.actor_target, batch.next_obs)
        q_next = algo.critic_target(batch.next_obs, a_next, batch.extras["next_topology"])
    expected = batch.reward + algo.config.gamma * (~batch.terminated).float()[:, None] * (
        q_next - algo.config.alpha * logp_next
    )
    assert torch.allclose(y, expected, atol=1e-6)
    assert torch.allclose(y[:4], batch.reward[:4])


def test_actor_loss_does_not_touch_the_critic_weights():
    algo, _ = filled("maac", overrides=SMALL_ATTENTION)
    loss, _ = algo.actor_loss(algo.sample())
    loss.backward()
    assert all(p.grad is None for p in algo.critic.parameters())
    assert all(p.grad is not None for p in algo.actor.parameters())


def test_maac_save_then_load_gives_identical_actions_and_updates():
    algo, result = filled("maac", seed=2, overrides=SMALL_ATTENTION)
    for _ in range(3):
        algo.update()
    clone = make_algorithm("maac", SPEC, SMALL_ATTENTION, seed=9)
    clone.load_state_dict(algo.state_dict())
    assert torch.equal(clone.act(result.obs, None, deterministic=True), algo.act(result.obs, None, deterministic=True))
    assert torch.equal(
        clone.act(result.obs, None, deterministic=False), algo.act(result.obs, None, deterministic=False)
    )
    assert clone.update() == algo.update()


def test_maac_config_comes_from_its_toml_file_and_heads_must_divide_the_width():
    cfg = algorithm_config("maac")
    assert cfg.n_heads == 4 and cfg.embed_dim == 64 and cfg.activation == "leaky_relu" and cfg.alpha == 0.01
    with pytest.raises(ConfigError, match="embed_dim"):
        algorithm_config("maac", {"embed_dim": 30, "n_heads": 4})


@pytest.mark.slow
def test_maac_beats_the_random_policy_on_simple_spread(tmp_path):
    """1.5-5 min on one core, by load: the docs/baselines.md protocol (30k env steps, 8 envs, one
    update per batched step), seed 0."""
    pytest.importorskip("mpe2")
    from samarl.experiments.mpe_check import run_seed

    result = run_seed("maac", 0, run_root=tmp_path, overrides={"batch_size": 256})
    assert result["return_mean"] > result["random_return_mean"] + 3.0, result
