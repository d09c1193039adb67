"""MASAC: soft twin critics, tanh-Gaussian shared actor, automatic entropy tuning."""

import math

import pytest
import torch

from samarl.algos.core.agents import joint_actions
from samarl.algos.masac import MASAC
from samarl.algos.registry import algorithm_config, make_algorithm
from test_maddpg import SMALL, SPEC, filled


def snapshot(module):
    return [p.detach().clone() for p in module.parameters()]


def test_one_update_changes_actor_critics_and_temperature_and_reports_finite_losses():
    algo, _ = filled("masac")
    assert isinstance(algo, MASAC) and algo.critic.n_members == 2
    actor0, critic0, target0 = snapshot(algo.actor), snapshot(algo.critic), snapshot(algo.critic_target)
    alpha0 = algo.temperature.alpha.item()
    metrics = algo.update()
    assert set(metrics) >= {"critic_loss", "actor_loss", "alpha", "alpha_loss", "entropy", "q_mean"}
    assert all(math.isfinite(v) for v in metrics.values())
    assert all(not torch.equal(a, b) for a, b in zip(actor0, algo.actor.parameters()))
    assert all(not torch.equal(a, b) for a, b in zip(critic0, algo.critic.parameters()))
    assert all(not torch.equal(a, b) for a, b in zip(target0, algo.critic_target.parameters()))
    assert algo.temperature.alpha.item() != alpha0 and algo.updates == 1


def test_actions_are_bounded_samples_and_deterministic_actions_are_tanh_of_the_mean():
    algo, result = filled("masac")
    a = algo.act(result.obs, None, deterministic=False)
    assert a.shape == (4, 3, 2) and a.abs().max() < 1.0
    assert not torch.equal(a, algo.act(result.obs, None, deterministic=False))
    mean, _ = algo.actor.distribution_params(torch.cat([result.obs, torch.eye(3).expand(4, 3, 3)], -1))
    assert torch.allclose(algo.act(result.obs, None, deterministic=True), torch.tanh(mean))


@pytest.mark.parametrize("raised_member", [0, 1])
def test_td_target_is_the_soft_clipped_double_q_backup_cut_at_termination(raised_member):
    algo, _ = filled("masac")
    with torch.no_grad():  # make one twin target much larger: the backup must use the other
        algo.critic_target.linears[-1].bias[raised_member] += 10.0
    batch = algo.sample()
    batch.terminated[:4] = True
    gen_state = algo.generator.get_state()
    y = algo.td_target(batch)
    algo.generator.set_state(gen_state)  # replay the same next-action samples
    with torch.no_grad():
        a_next, logp_next = algo.policy(batch.next_obs)
        q_next = algo.q_values(algo.critic_target, batch.next_state, joint_actions(a_next))[1 - raised_member]
        soft = q_next - algo.temperature.alpha * logp_next
    expected = batch.reward + algo.config.gamma * (~batch.terminated).float()[:, None] * soft
    assert torch.allclose(y, expected, atol=1e-6)
    assert torch.allclose(y[:4], batch.reward[:4])


def test_the_entropy_target_is_minus_the_action_dimension_by_default():
    assert make_algorithm("masac", SPEC, SMALL).temperature.target_entropy == -SPEC.act_dim
    assert make_algorithm("masac", SPEC, {**SMALL, "target_entropy": -0.5}).temperature.target_entropy == -0.5


@pytest.mark.parametrize("target_entropy, direction", [(10.0, +1), (-50.0, -1)])
def test_temperature_moves_toward_the_entropy_target(target_entropy, direction):
    """alpha rises while the policy's entropy is below the target and falls while it is above."""
    algo, _ = filled("masac", overrides={**SMALL, "target_entropy": target_entropy, "alpha_lr": 1e-2})
    alpha0 = algo.temperature.alpha.item()
    for _ in range(5):
        metrics = algo.update()
        assert (metrics["entropy"] < target_entropy) == (direction > 0)
    assert (algo.temperature.alpha.item() - alpha0) * direction > 0


def test_actor_loss_does_not_touch_the_critic_weights():
    algo, _ = filled("masac")
    loss, _ = algo.actor_loss(algo.sample())
    loss.backward()
    assert all(p.grad is None for p in algo.critic.parameters())
    assert all(p.grad is not None for p in algo.actor.parameters())


def test_masac_save_then_load_gives_identical_actions_and_updates():
    algo, result = filled("masac", seed=2)
    for _ in range(3):
        algo.update()
    clone = make_algorithm("masac", SPEC, SMALL, seed=9)
    clone.load_state_dict(algo.state_dict())
    assert torch.equal(clone.act(result.obs, None, deterministic=True), algo.act(result.obs, None, deterministic=True))
    assert torch.equal(
        clone.act(result.obs, None, deterministic=False), algo.act(result.obs, None, deterministic=False)
    )
    assert clone.update() == algo.update()
    assert clone.temperature.alpha.item() == algo.temperature.alpha.item()


def test_masac_config_comes_from_its_toml_file():
    cfg = algorithm_config("masac", {"alpha_lr": 3e-4})
    assert cfg.alpha_lr == 3e-4 and cfg.initial_alpha == 0.1 and cfg.hidden == (64, 64) and cfg.target_entropy is None


@pytest.mark.slow
def test_masac_beats_the_random_policy_on_simple_spread(tmp_path):
    """1-4 min on one core, by load: the docs/baselines.md protocol (30k env steps, 8 envs, one
    update per batched step), seed 0."""
    pytest.importorskip("mpe2")
    from samarl.experiments.mpe_check import run_seed

    result = run_seed("masac", 0, run_root=tmp_path, overrides={"batch_size": 256})
    assert result["return_mean"] > result["random_return_mean"] + 3.0, result
