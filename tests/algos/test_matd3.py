"""MATD3: twin critics, target policy smoothing, delayed actor updates."""

import pytest
import torch

from samarl.algos.matd3 import MATD3
from samarl.algos.registry import make_algorithm
from test_maddpg import SMALL, SPEC, filled


def test_matd3_has_two_critic_members_evaluated_together():
    algo, _ = filled("matd3")
    assert isinstance(algo, MATD3) and algo.critic.n_members == 2
    _, q = algo.critic_loss(algo.sample())
    assert q.shape == (2, 32, 3) and not torch.allclose(q[0], q[1])


def test_target_uses_the_smaller_of_the_twin_target_critics():
    algo, _ = filled("matd3")
    batch = algo.sample()
    gen_state = algo.generator.get_state()
    y = algo.td_target(batch)
    algo.generator.set_state(gen_state)  # replay the same smoothing noise
    with torch.no_grad():
        from samarl.algos.core.agents import joint_actions

        q_next = algo.q_values(algo.critic_target, batch.next_state, joint_actions(algo.target_actions(batch.next_obs)))
    expected = batch.reward + algo.config.gamma * (~batch.terminated).float()[:, None] * q_next.min(0).values
    assert torch.allclose(y, expected, atol=1e-6)
    assert (q_next.min(0).values <= q_next[0]).all() and (q_next.min(0).values < q_next[0]).any()


def test_target_smoothing_noise_is_clipped():
    algo = make_algorithm("matd3", SPEC, {**SMALL, "target_noise": 5.0, "target_noise_clip": 0.1})
    next_obs = torch.randn(500, 3, 6)
    smooth = algo.target_actions(next_obs)
    clean = algo.policy(algo.actor_target, next_obs)
    diff = (smooth - clean).abs()
    assert diff.max() <= 0.1 + 1e-6 and diff.mean() > 0.05


def test_actor_and_targets_move_only_every_policy_delay_updates():
    algo, _ = filled("matd3", overrides={**SMALL, "policy_delay": 2})
    snapshot = lambda m: [p.clone() for p in m.parameters()]  # noqa: E731
    actor, target = snapshot(algo.actor), snapshot(algo.critic_target)
    m0 = algo.update()  # update 0: 0 % 2 == 0, actor moves
    assert "actor_loss" in m0 and not torch.equal(actor[0], next(algo.actor.parameters()))
    actor, target, critic = snapshot(algo.actor), snapshot(algo.critic_target), snapshot(algo.critic)
    m1 = algo.update()  # update 1: critic only
    assert "actor_loss" not in m1
    assert all(torch.equal(a, b) for a, b in zip(actor, algo.actor.parameters()))
    assert all(torch.equal(a, b) for a, b in zip(target, algo.critic_target.parameters()))
    assert not torch.equal(critic[0], next(algo.critic.parameters()))


def test_matd3_save_then_load_gives_identical_actions():
    algo, result = filled("matd3", seed=2)
    for _ in range(3):
        algo.update()
    clone = make_algorithm("matd3", SPEC, SMALL, seed=9)
    clone.load_state_dict(algo.state_dict())
    assert torch.equal(
        clone.act(result.obs, None, deterministic=False), algo.act(result.obs, None, deterministic=False)
    )
    assert clone.update() == algo.update()


@pytest.mark.slow
def test_matd3_beats_the_random_policy_on_simple_spread(tmp_path):
    """40k environment steps, 4 updates per batched step of 8 envs (704 s measured on a shared
    two-core machine under heavy load)."""
    pytest.importorskip("mpe2")
    from samarl.algos.core.trainer import Trainer, TrainerConfig, evaluate_returns
    from samarl.env.mpe import make_mpe_env

    env, eval_env = make_mpe_env(num_envs=8, seed=0), make_mpe_env(num_envs=10, seed=10_000)
    algo = make_algorithm("matd3", env.spec, {"batch_size": 256}, seed=0)
    cfg = TrainerConfig(
        total_env_steps=40_000,
        num_envs=8,
        warmup_steps=5_000,
        updates_per_step=4,
        eval_interval=0,
        checkpoint_interval=0,
        run_dir=str(tmp_path),
        progress=False,
    )
    Trainer(cfg, algo, env).train()

    class Uniform:
        def act(self, obs, state, *, deterministic):
            return torch.rand(obs.shape[:-1] + (2,), generator=gen) * 2 - 1

    gen = torch.Generator().manual_seed(0)
    learned = evaluate_returns(eval_env, algo, 20, seed=99)["return_mean"]
    random_policy = evaluate_returns(eval_env, Uniform(), 20, seed=99)["return_mean"]
    assert learned > random_policy + 5.0, (learned, random_policy)
