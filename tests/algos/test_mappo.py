"""MAPPO: acting, the rollout contract, GAE and bootstrapping, the clipped objectives, one update,
checkpoints; slow: it learns simple_spread_v3 and 4v2-calm."""

import dataclasses
import math
import tempfile

import pytest
import torch

import samarl
from samarl.algos.core.synthetic import SyntheticEnv
from samarl.algos.core.trainer import Trainer, TrainerConfig, evaluate_returns
from samarl.algos.mappo import value_input
from samarl.algos.registry import algorithm_config, make_algorithm
from samarl.env.config import ConfigError
from samarl.env.mpe import make_mpe_env
from samarl.env.spec import EnvSpec

SPEC = EnvSpec(n_agents=3, obs_dim=6, state_dim=10, act_dim=2, n_scenes=4, episode_limit=5)
SMALL = {"rollout_length": 8, "hidden": [32, 32], "ppo_epochs": 2, "num_minibatches": 2}


def filled(steps=8, seed=0, overrides=SMALL, env=None):
    algo = make_algorithm("mappo", SPEC, overrides, seed=seed)
    env = env or SyntheticEnv(SPEC, num_envs=4, seed=seed)
    before = env.reset()
    for _ in range(steps):
        actions = algo.act(before.obs, before.state, deterministic=False)
        after = env.step(actions)
        algo.record(before, actions, after)
        before = after
    return algo, before


def identity_value_norm(algo):
    """ValueNorm statistics with mean 0 and variance 1, so denormalize is the identity."""
    algo.value_norm.running_mean.zero_()
    algo.value_norm.running_mean_sq.fill_(1.0)
    algo.value_norm.debias.fill_(1.0)


def test_registered_with_its_toml_and_bad_values_fail_at_load():
    cfg = algorithm_config("mappo")
    assert cfg.clip_eps == 0.2 and cfg.ppo_epochs == 10 and cfg.hidden == (64, 64)
    with pytest.raises(ConfigError, match="clip_eps"):
        algorithm_config("mappo", {"clip_eps": -1.0})
    with pytest.raises(ConfigError, match="value_input"):
        algorithm_config("mappo", {"value_input": "everything"})


def test_actions_are_clipped_gaussian_samples_and_evaluation_is_the_clipped_mean():
    algo = make_algorithm("mappo", SPEC, {**SMALL, "initial_action_std": 0.3})
    obs = torch.zeros(4000, 3, 6)
    a = algo.act(obs, None, deterministic=False)
    assert a.shape == (4000, 3, 2) and a.abs().max() <= 1.0
    u, _ = algo._behaviour
    mean = algo.actor.mean(torch.cat([obs, torch.eye(3).expand(4000, 3, 3)], -1))
    assert abs((u - mean).std().item() - 0.3) < 0.01
    assert torch.equal(a, u.clamp(-1, 1))
    assert torch.equal(algo.act(obs, None, deterministic=True), mean.clamp(-1, 1))


def test_ready_after_rollout_length_steps_and_update_clears_the_rollout():
    algo, _ = filled(steps=7)
    assert not algo.ready()
    algo, _ = filled(steps=8)
    assert algo.ready()
    algo.update()
    assert not algo.ready() and len(algo.rollout) == 0


def test_record_refuses_actions_the_policy_did_not_sample():
    algo = make_algorithm("mappo", SPEC, SMALL)
    env = SyntheticEnv(SPEC, num_envs=4)
    before = env.reset()
    uniform = torch.rand(4, 3, 2) * 2 - 1  # the trainer's warm-up actions
    with pytest.raises(ValueError, match="warmup_steps=0"):
        algo.record(before, uniform, env.step(uniform))


def test_one_update_changes_actor_and_critic_and_reports_finite_losses():
    algo, _ = filled()
    actor0 = [p.clone() for p in algo.actor.parameters()]
    critic0 = [p.clone() for p in algo.critic.parameters()]
    metrics = algo.update()
    assert set(metrics) >= {"actor_loss", "value_loss", "entropy", "approx_kl", "clip_fraction"}
    assert all(math.isfinite(v) for v in metrics.values())
    assert all(not torch.equal(a, b) for a, b in zip(actor0, algo.actor.parameters()))
    assert all(not torch.equal(a, b) for a, b in zip(critic0, algo.critic.parameters()))
    assert algo.updates == 1 and algo.value_norm.debias.item() > 0


def test_gae_matches_a_hand_computed_example():
    """One environment, one agent row, three steps, no episode end, gamma 0.9, lambda 0.8:
    delta = (1 + 0.9*1 - 0.5, 0 + 0.9*(-1) - 1, 2 + 0.9*3 + 1) = (1.4, -1.9, 5.7)
    A_2 = 5.7, A_1 = -1.9 + 0.72*5.7 = 2.204, A_0 = 1.4 + 0.72*2.204 = 2.98688."""
    algo = make_algorithm("mappo", SPEC, {**SMALL, "gamma": 0.9, "gae_lambda": 0.8})
    identity_value_norm(algo)
    algo.values = lambda obs, state: obs[..., 0]  # V read off the observation
    v = torch.tensor([0.5, 1.0, -1.0]).view(3, 1, 1)
    v_next = torch.tensor([1.0, -1.0, 3.0]).view(3, 1, 1)
    no = torch.zeros(3, 1, dtype=torch.bool)
    rollout = {"obs": v[..., None], "state": torch.zeros(3, 1, 1), "next_obs": v_next[..., None],
               "next_state": torch.zeros(3, 1, 1), "reward": torch.tensor([1.0, 0.0, 2.0]).view(3, 1, 1),
               "terminated": no, "truncated": no}
    adv, ret, v_old = algo.advantages_and_returns(rollout)
    assert torch.allclose(adv.flatten(), torch.tensor([2.98688, 2.204, 5.7]), atol=1e-5)
    assert torch.allclose(ret, adv + v) and torch.equal(v_old, v)


def test_truncated_episodes_bootstrap_from_their_final_state_and_terminated_ones_do_not():
    gamma = 0.9
    overrides = {**SMALL, "rollout_length": 4, "gamma": gamma}
    short = dataclasses.replace(SPEC, episode_limit=2)  # no terminations: steps 1 and 3 end by truncation
    algo, _ = filled(steps=4, overrides=overrides, env=SyntheticEnv(short, num_envs=4, seed=1, terminate_prob=0.0))
    identity_value_norm(algo)
    rollout = algo.rollout.data()
    assert rollout["truncated"][1].all() and not rollout["terminated"].any()
    _, ret, _ = algo.advantages_and_returns(rollout)
    with torch.no_grad():
        v_final = algo.values(rollout["next_obs"][1], rollout["next_state"][1])  # V(final state)
        v_reset = algo.values(rollout["obs"][2], rollout["state"][2])  # V(first state of the next episode)
    assert torch.allclose(ret[1], rollout["reward"][1] + gamma * v_final, atol=1e-6)
    assert not torch.allclose(v_final, v_reset, atol=1e-3)
    # every step terminates: the return is the reward alone
    algo, _ = filled(steps=4, overrides=overrides, env=SyntheticEnv(SPEC, num_envs=4, seed=1, terminate_prob=1.0))
    rollout = algo.rollout.data()
    _, ret, _ = algo.advantages_and_returns(rollout)
    assert torch.allclose(ret, rollout["reward"])


def _actor_grad(algo, ratio: float, advantage: float) -> float:
    """|d L^CLIP / d theta| for one sample whose probability ratio is `ratio`."""
    x = torch.randn(1, SPEC.obs_dim + SPEC.n_agents, generator=torch.Generator().manual_seed(0))
    u = torch.tensor([[0.2, -0.3]])
    with torch.no_grad():
        log_prob = algo.actor.distribution(x).log_prob(u).sum(-1)
    algo.actor.zero_grad()
    loss, _ = algo.policy_loss(x, u, log_prob - math.log(ratio), torch.tensor([advantage]))
    loss.backward()
    return sum(p.grad.abs().sum().item() for p in algo.actor.parameters() if p.grad is not None)


def test_clipped_objective_is_flat_outside_the_clip_range():
    algo = make_algorithm("mappo", SPEC, {**SMALL, "entropy_coef": 0.0, "clip_eps": 0.2})
    assert _actor_grad(algo, 1.5, +1.0) == 0.0  # rho > 1 + eps, A > 0: clipped, flat
    assert _actor_grad(algo, 0.5, -1.0) == 0.0  # rho < 1 - eps, A < 0: clipped, flat
    assert _actor_grad(algo, 1.1, +1.0) > 0.0  # inside the range
    assert _actor_grad(algo, 0.5, +1.0) > 0.0  # the pessimistic min keeps the unclipped term here


def test_value_loss_is_flat_where_the_clipped_prediction_is_worse():
    algo = make_algorithm("mappo", SPEC, {**SMALL, "value_clip_eps": 0.2})
    value = torch.tensor([0.5], requires_grad=True)
    # V moved 0.5 from V_old = 0 toward R = 1; the clipped prediction 0.2 is further from R.
    algo.value_loss(value, torch.tensor([0.0]), torch.tensor([1.0])).backward()
    assert value.grad.item() == 0.0
    value = torch.tensor([0.1], requires_grad=True)  # inside the clip range: plain squared error
    algo.value_loss(value, torch.tensor([0.0]), torch.tensor([1.0])).backward()
    assert value.grad.item() == pytest.approx(2 * (0.1 - 1.0))


def test_value_input_is_agent_specific_state_or_state_with_agent_id():
    obs, state = torch.randn(2, 3, 6), torch.randn(2, 10)
    x = value_input(obs, state, "agent_specific")
    assert x.shape == (2, 3, 10 + 6 + 3)
    assert torch.equal(x[:, 1, :10], state) and torch.equal(x[:, 1, 10:16], obs[:, 1])
    assert torch.equal(x[:, 1, 16:], torch.tensor([0.0, 1.0, 0.0]).expand(2, 3))
    assert value_input(obs, state, "state").shape == (2, 3, 10 + 3)


def test_save_then_load_gives_identical_actions():
    algo, result = filled()
    algo.update()
    algo, result = filled(steps=3)  # a partly filled rollout travels too
    restored = make_algorithm("mappo", SPEC, SMALL, seed=123)
    restored.load_state_dict(algo.state_dict())
    assert torch.equal(algo.act(result.obs, None, deterministic=True), restored.act(result.obs, None, deterministic=True))
    assert torch.equal(algo.act(result.obs, None, deterministic=False), restored.act(result.obs, None, deterministic=False))
    assert len(restored.rollout) == 3


def test_a_run_resumed_mid_rollout_continues_exactly(tmp_path):
    """Split at 30 batched steps, 6 steps into the fourth rollout of 8: the stored half rollout,
    the value normaliser and the generators travel in the checkpoint."""

    def trainer(run_dir, total):
        env = SyntheticEnv(SPEC, num_envs=2, seed=0)
        cfg = TrainerConfig(total_env_steps=total, num_envs=2, warmup_steps=0, eval_interval=0,
                            checkpoint_interval=0, seed=3, run_dir=str(run_dir), progress=False)
        return Trainer(cfg, make_algorithm("mappo", SPEC, SMALL, seed=0), env)

    full = trainer(tmp_path / "full", 120)
    full.train()
    trainer(tmp_path / "split", 60).train()
    algo = make_algorithm("mappo", SPEC, SMALL, seed=0)
    resumed = Trainer.resume(tmp_path / "split", algo, SyntheticEnv(SPEC, num_envs=2, seed=0), total_env_steps=120)
    resumed.train()
    for a, b in ((full.algo.actor, algo.actor), (full.algo.critic, algo.critic)):
        assert all(torch.equal(p, q) for p, q in zip(a.parameters(), b.parameters()))
    assert torch.equal(full.algo.value_norm.running_mean, algo.value_norm.running_mean)
    assert full.updates == resumed.updates == 7


# ---------------------------------------------------------------------------- learning (slow)


def _train(env, steps, seed=0):
    algo = make_algorithm("mappo", env.spec, seed=seed)
    with tempfile.TemporaryDirectory() as run_dir:
        cfg = TrainerConfig(total_env_steps=steps, num_envs=env.num_envs, warmup_steps=0, eval_interval=0,
                            checkpoint_interval=0, seed=seed, run_dir=run_dir, progress=False)
        trainer = Trainer(cfg, algo, env)
        trainer.train()
        trainer.close()
    return algo


class _Uniform:
    def __init__(self, act_dim):
        self.act_dim, self.generator = act_dim, torch.Generator().manual_seed(0)

    def act(self, obs, state, *, deterministic):
        return torch.rand(*obs.shape[:-1], self.act_dim, generator=self.generator) * 2 - 1


@pytest.mark.slow
def test_mappo_beats_the_random_policy_on_simple_spread():
    env = make_mpe_env("simple_spread_v3", num_envs=32, seed=0)
    eval_env = make_mpe_env("simple_spread_v3", num_envs=10, seed=10_000)
    algo = _train(env, 60_000)
    trained = evaluate_returns(eval_env, algo, 100, seed=10_000)["return_mean"]
    random = evaluate_returns(eval_env, _Uniform(2), 100, seed=10_000)["return_mean"]
    # measured: about -19 against -25 per agent and episode at this budget
    assert trained > random + 4.0, (trained, random)


@pytest.mark.slow
def test_mappo_learns_to_keep_formation_on_4v2_calm():
    """48k environment steps of 32 worlds. At this budget MAPPO's return on 4v2-calm is not
    reliably better than that of its untrained policy. Over training seeds 0-3
    (`python scripts/learning_check_seeds.py --algo mappo`), the return of its stochastic policy rose in three
    (-563 to -418, -682 to -590, -623 to -120) and fell in one (-658 to -853). Its deterministic
    policy (-76 to -445) stays below standing still (about -29), though far above random actions
    (about -880). What it learned in every seed is the formation term of the reward: the stochastic
    policy's formation penalty fell to 0.22-0.28 of the untrained policy's (0.95 with the actor's
    learning rate at 1e-12). That is the check (under 0.6)."""
    env = samarl.make_env("4v2-calm", num_envs=32, seed=0, autoreset=True)
    eval_env = samarl.make_env("4v2-calm", num_envs=8, seed=10_000, autoreset=True)
    untrained = make_algorithm("mappo", env.spec, seed=0)
    before = evaluate_returns(eval_env, untrained, 8, seed=10_000, deterministic=False)["return_form_mean"]
    algo = _train(env, 48_000)
    after = evaluate_returns(eval_env, algo, 8, seed=10_000, deterministic=False)["return_form_mean"]
    assert before < 0 and after > 0.6 * before, (after, before)
