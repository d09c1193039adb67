"""MADDPG: shapes, one update, the TD target, checkpoints."""

import pytest
import torch

from samarl.algos.core.agents import joint_actions
from samarl.algos.core.synthetic import SyntheticEnv
from samarl.algos.maddpg import MADDPG
from samarl.algos.registry import algorithm_config, make_algorithm
from samarl.env.config import ConfigError
from samarl.env.spec import EXTRAS, EnvSpec
from stepping import collect

SPEC = EnvSpec(n_agents=3, obs_dim=6, state_dim=10, act_dim=2, n_scenes=4, episode_limit=5, extras=tuple(EXTRAS))
SMALL = {"batch_size": 32, "buffer_size": 500, "hidden": [32, 32]}


def filled(name="maddpg", steps=20, seed=0, overrides=SMALL):
    algo = make_algorithm(name, SPEC, overrides, seed=seed)
    env = SyntheticEnv(SPEC, num_envs=4, seed=seed)
    before = collect(algo, env, steps)
    return algo, before


def test_actions_have_the_spec_shape_and_bounds():
    algo, result = filled()
    a = algo.act(result.obs, result.state, deterministic=False)
    assert a.shape == (4, 3, 2) and a.abs().max() <= 1.0
    assert torch.equal(algo.act(result.obs, None, deterministic=True), algo.act(result.obs, None, deterministic=True))


def test_exploration_adds_gaussian_noise_of_the_configured_scale():
    algo = make_algorithm("maddpg", SPEC, {**SMALL, "exploration_noise": 0.05})
    obs = torch.zeros(2000, 3, 6)
    noise = algo.act(obs, None, deterministic=False) - algo.act(obs, None, deterministic=True)
    assert abs(noise.std().item() - 0.05) < 0.005


def test_ready_only_with_a_full_batch():
    algo = make_algorithm("maddpg", SPEC, SMALL)
    assert not algo.ready()
    algo, _ = filled(steps=8)  # 32 rows
    assert algo.ready()


def test_one_update_changes_actor_and_critic_and_reports_finite_losses():
    algo, _ = filled()
    actor0 = [p.clone() for p in algo.actor.parameters()]
    critic0 = [p.clone() for p in algo.critic.parameters()]
    target0 = [p.clone() for p in algo.critic_target.parameters()]
    metrics = algo.update()
    assert set(metrics) >= {"critic_loss", "actor_loss", "q_mean"}
    assert all(torch.isfinite(torch.tensor(v)) for v in metrics.values())
    assert all(not torch.equal(a, b) for a, b in zip(actor0, algo.actor.parameters()))
    assert all(not torch.equal(a, b) for a, b in zip(critic0, algo.critic.parameters()))
    assert all(not torch.equal(a, b) for a, b in zip(target0, algo.critic_target.parameters()))
    assert algo.updates == 1


def test_td_target_is_reward_plus_discounted_target_q_cut_at_termination():
    algo, _ = filled()
    batch = algo.sample()
    batch.terminated[:4] = True
    y = algo.td_target(batch)
    with torch.no_grad():
        a_next = torch.tanh(algo.actor_target.body(torch.cat([batch.next_obs, torch.eye(3).expand(32, 3, 3)], -1)))
        x = torch.cat(
            [batch.next_state[:, None].expand(32, 3, 10), joint_actions(a_next), torch.eye(3).expand(32, 3, 3)], -1
        )
        q_next = algo.critic_target.forward_shared(x)[0, ..., 0]
    expected = batch.reward + algo.config.gamma * (~batch.terminated).float()[:, None] * q_next
    assert torch.allclose(y, expected, atol=1e-6)
    assert torch.allclose(y[:4], batch.reward[:4])


def test_the_critic_fits_a_fixed_target():
    """With the actor and targets left alone, critic updates drive its loss down."""
    algo, _ = filled(overrides={**SMALL, "critic_lr": 3e-3})
    batch = algo.sample()
    first, _ = algo.critic_loss(batch)
    for _ in range(150):
        loss, _ = algo.critic_loss(batch)
        algo.critic_optim.zero_grad()
        loss.backward()
        algo.critic_optim.step()
    assert loss.item() < 0.3 * first.item()


def test_actor_loss_does_not_touch_the_critic_weights():
    algo, _ = filled()
    algo.actor_loss(algo.sample()).backward()
    assert all(p.grad is None for p in algo.critic.parameters())
    assert all(p.grad is not None for p in algo.actor.parameters())


def test_save_then_load_gives_identical_actions_and_updates():
    algo, result = filled(seed=3)
    algo.update()
    state = algo.state_dict()
    clone = make_algorithm("maddpg", SPEC, SMALL, seed=123)  # different init, overwritten by the load
    clone.load_state_dict(state)
    assert torch.equal(clone.act(result.obs, None, deterministic=True), algo.act(result.obs, None, deterministic=True))
    assert torch.equal(
        clone.act(result.obs, None, deterministic=False), algo.act(result.obs, None, deterministic=False)
    )
    assert clone.update() == algo.update()
    assert all(torch.equal(a, b) for a, b in zip(clone.actor.parameters(), algo.actor.parameters()))


def test_same_seed_same_networks_and_no_change_to_the_global_generator():
    state = torch.get_rng_state()
    a = make_algorithm("maddpg", SPEC, SMALL, seed=5)
    assert torch.equal(torch.get_rng_state(), state)
    b = make_algorithm("maddpg", SPEC, SMALL, seed=5)
    c = make_algorithm("maddpg", SPEC, SMALL, seed=6)
    assert torch.equal(a.actor.body.net[0].weight, b.actor.body.net[0].weight)
    assert not torch.equal(a.actor.body.net[0].weight, c.actor.body.net[0].weight)


def test_config_comes_from_the_toml_file_with_overrides():
    cfg = algorithm_config("maddpg", {"gamma": 0.9})
    assert cfg.gamma == 0.9 and cfg.batch_size == 1024 and cfg.hidden == (64, 64)
    assert isinstance(make_algorithm("maddpg", SPEC, SMALL), MADDPG)


def test_bad_hyperparameters_fail_with_the_field_name():
    with pytest.raises(ConfigError, match="batch_sise"):
        algorithm_config("maddpg", {"batch_sise": 3})
    with pytest.raises(ConfigError, match="gamma"):
        algorithm_config("maddpg", {"gamma": 1.5})
    with pytest.raises(ConfigError, match="maddpg"):
        make_algorithm("mddpg", SPEC)
