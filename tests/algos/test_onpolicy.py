"""The batched on-policy core and its two algorithms, MAPPO and SA-MARL: acting, the rollout
contract, GAE with bootstrapping from final states, the clipped objectives, value and reward
normalisation, the learning-rate schedule, SA-MARL's scene identification and fusion,
checkpoints and exact resume."""

import dataclasses
import math

import pytest
import torch

from samarl.algos.core.agents import AgentInputs
from samarl.algos.core.networks import MLP
from samarl.algos.core.onpolicy import ReturnScale, clipped_surrogate
from samarl.algos.core.synthetic import SyntheticEnv
from samarl.algos.core.trainer import Trainer, TrainerConfig
from samarl.algos.mappo import value_input
from samarl.algos.registry import algorithm_config, make_algorithm
from samarl.env.config import ConfigError
from samarl.env.spec import EXTRAS, EnvSpec
from stepping import collect

SPEC = EnvSpec(n_agents=3, obs_dim=6, state_dim=10, act_dim=2, n_scenes=4, episode_limit=5, extras=tuple(EXTRAS))
SMALL = {"rollout_length": 8, "hidden": [32, 32], "ppo_epochs": 2, "num_minibatches": 2}
SAMARL_SMALL = {**SMALL, "latent_dim": 16, "encoder_hidden": [16], "critic_hidden": [16], "n_heads": 2}
SMALL_OF = {"mappo": {**SMALL, "critic_hidden": [32, 32]}, "samarl": SAMARL_SMALL}
ALGOS = ("mappo", "samarl")


def filled(name="mappo", steps=8, seed=0, overrides=None, env=None):
    algo = make_algorithm(name, SPEC, overrides if overrides is not None else SMALL_OF[name], seed=seed)
    env = env or SyntheticEnv(SPEC, num_envs=4, seed=seed)
    before = collect(algo, env, steps)
    return algo, before


def test_registered_with_their_toml_and_bad_values_fail_at_load():
    for name in ALGOS:
        cfg = algorithm_config(name)
        assert cfg.rollout_length == 32 and cfg.ppo_epochs == 4 and cfg.gamma == 0.99
        with pytest.raises(ConfigError, match="clip_eps"):
            algorithm_config(name, {"clip_eps": -1.0})
    assert algorithm_config("mappo").value_normalization and algorithm_config("mappo").value_clip_eps == 0.2
    with pytest.raises(ConfigError, match="value_input"):
        algorithm_config("mappo", {"value_input": "everything"})
    with pytest.raises(ConfigError, match="fusion_weight_range"):
        algorithm_config("samarl", {"fusion_weight_range": [0.8, 0.2]})


@pytest.mark.parametrize("name", ALGOS)
def test_actions_are_clipped_gaussian_samples_and_evaluation_is_the_clipped_mean(name):
    algo = make_algorithm(name, SPEC, {**SMALL_OF[name], "initial_action_std": 0.3, "normalize_observations": False})
    obs = torch.zeros(4000, 3, 6)
    a = algo.act(obs, None, deterministic=False)
    assert a.shape == (4000, 3, 2) and a.abs().max() <= 1.0
    x, u, _ = algo._behaviour
    mean = algo.actor.mean(x)
    assert abs((u - mean).std().item() - 0.3) < 0.01
    assert torch.equal(a, u.clamp(-1, 1))
    assert torch.equal(algo.act(obs, None, deterministic=True), mean.clamp(-1, 1))


@pytest.mark.parametrize("name", ALGOS)
def test_ready_after_rollout_length_steps_update_learns_and_clears(name):
    algo, _ = filled(name, steps=7)
    assert not algo.ready()
    algo, _ = filled(name, steps=8)
    assert algo.ready()
    actor = [p.clone() for p in algo.actor.parameters()]
    critic = [p.clone() for p in algo.critic.parameters()]
    metrics = algo.update()
    assert all(math.isfinite(v) for v in metrics.values())
    assert not algo.ready() and algo.rollout.t == 0 and algo.updates == 1
    assert any(not torch.equal(a, b) for a, b in zip(actor, algo.actor.parameters()))
    assert any(not torch.equal(a, b) for a, b in zip(critic, algo.critic.parameters()))


def test_record_refuses_actions_the_policy_did_not_sample():
    algo = make_algorithm("mappo", SPEC, SMALL_OF["mappo"])
    env = SyntheticEnv(SPEC, num_envs=2)
    before = env.reset()
    algo.act(before.obs, before.state, deterministic=False)
    other = torch.zeros(2, 3, 2)
    with pytest.raises(ValueError, match="on-policy"):
        algo.record(before, other, env.step(other))


def _identity_values(algo, channels=1):
    """V read off the first observation entry (un-normalised), every channel alike."""
    algo.config = algo.config.model_copy(
        update={"normalize_observations": False, "normalize_rewards": False, "value_normalization": False}
    )
    algo.critic_input = lambda obs, state: obs
    algo.critic_forward = lambda x, topology: (x[..., :1].expand(*x.shape[:-1], channels), {})


def test_gae_matches_a_hand_computed_example():
    """One world, one agent row, three steps, no episode end, gamma 0.9, lambda 0.8:
    delta = (1 + 0.9*1 - 0.5, 0 + 0.9*(-1) - 1, 2 + 0.9*3 + 1) = (1.4, -1.9, 5.7)
    A_2 = 5.7, A_1 = -1.9 + 0.72*5.7 = 2.204, A_0 = 1.4 + 0.72*2.204 = 2.98688."""
    spec = dataclasses.replace(SPEC, n_agents=1)
    algo = make_algorithm("mappo", spec, {**SMALL, "gamma": 0.9, "gae_lambda": 0.8, "rollout_length": 3})
    _identity_values(algo)
    v = [0.5, 1.0, -1.0, 3.0]  # V(s_0..s_3)
    no = torch.zeros(1, dtype=torch.bool)
    for t, r in enumerate([1.0, 0.0, 2.0]):
        algo.rollout.add(
            actor_input=torch.zeros(1, 1, 7),
            raw_action=torch.zeros(1, 1, 2),
            log_prob=torch.zeros(1, 1),
            reward=torch.tensor([[[r]]]),
            obs=torch.full((1, 1, 6), v[t]),
            state=torch.zeros(1, 10),
            terminated=no,
            truncated=no,
        )
    algo.rollout.last = type(
        "Last",
        (),
        {
            "obs": torch.full((1, 1, 6), v[3]),
            "state": torch.zeros(1, 10),
            "extras": {},
        },
    )()
    adv, ret, old, _ = algo.advantages_and_returns()
    assert torch.allclose(adv.flatten(), torch.tensor([2.98688, 2.204, 5.7]), atol=1e-5)
    assert torch.allclose(ret.flatten(), adv.flatten() + torch.tensor(v[:3]))


def test_truncated_episodes_bootstrap_from_their_final_state_and_terminated_ones_do_not():
    gamma = 0.9
    overrides = {**SMALL, "rollout_length": 4, "gamma": gamma, "critic_hidden": [32]}
    short = dataclasses.replace(SPEC, episode_limit=2)  # no terminations: steps 1 and 3 end by truncation
    env = SyntheticEnv(short, num_envs=4, seed=1, terminate_prob=0.0)
    algo = make_algorithm("mappo", short, overrides)
    _identity_values(algo)
    before = env.reset()
    finals = {}
    for t in range(4):
        actions = algo.act(before.obs, before.state, deterministic=False)
        after = env.step(actions)
        algo.record(before, actions, after)
        if bool(after.done.any()):
            finals[t] = after.final_obs[..., 0].clone()
        before = after
    d = algo.rollout.data
    assert d["truncated"][1].all() and not d["terminated"].any()
    _, ret, _, _ = algo.advantages_and_returns()
    assert torch.allclose(ret[1, ..., 0], d["reward"][1, ..., 0] + gamma * finals[1], atol=1e-6)
    assert not torch.allclose(finals[1], d["obs"][2, ..., 0], atol=1e-3)  # the reset state differs
    # every step terminates: the return is the reward alone
    algo, _ = filled(
        "mappo", steps=4, overrides=overrides, env=SyntheticEnv(SPEC, num_envs=4, seed=1, terminate_prob=1.0)
    )
    _identity_values(algo)
    _, ret, _, _ = algo.advantages_and_returns()
    assert torch.allclose(ret, algo.rollout.data["reward"])


def _actor_grad(ratio: float, advantage: float) -> float:
    """|d L^CLIP / d mu| for one sample whose probability ratio is `ratio`."""
    mean = torch.zeros(1, 2, requires_grad=True)
    dist = torch.distributions.Normal(mean, torch.ones(1, 2))
    u = torch.tensor([[0.2, -0.3]])
    log_prob = dist.log_prob(u).sum(-1).detach()
    loss, _ = clipped_surrogate(dist, u, log_prob - math.log(ratio), torch.tensor([advantage]), 0.2, 0.0)
    loss.backward()
    return mean.grad.abs().sum().item()


def test_clipped_objective_is_flat_outside_the_clip_range():
    assert _actor_grad(1.5, +1.0) == 0.0  # rho > 1 + eps, A > 0: clipped, flat
    assert _actor_grad(0.5, -1.0) == 0.0  # rho < 1 - eps, A < 0: clipped, flat
    assert _actor_grad(1.1, +1.0) > 0.0  # inside the range
    assert _actor_grad(0.5, +1.0) > 0.0  # the pessimistic min keeps the unclipped term here


def test_value_loss_is_flat_where_the_clipped_prediction_is_worse():
    algo = make_algorithm("mappo", SPEC, {**SMALL_OF["mappo"], "value_clip_eps": 0.2})
    value = torch.tensor([[0.5]], requires_grad=True)
    # V moved 0.5 from V_old = 0 toward R = 1; the clipped prediction 0.2 is further from R.
    algo.value_error(value, torch.tensor([[0.0]]), torch.tensor([[1.0]])).backward()
    assert value.grad.item() == 0.0
    value = torch.tensor([[0.1]], requires_grad=True)  # inside the clip range: plain squared error
    algo.value_error(value, torch.tensor([[0.0]]), torch.tensor([[1.0]])).backward()
    assert value.grad.item() == pytest.approx(2 * (0.1 - 1.0))


def test_value_input_is_agent_specific_state_or_state_with_agent_id():
    obs, state = torch.randn(2, 3, 6), torch.randn(2, 10)
    x = value_input(obs, state, "agent_specific").concatenated()
    assert x.shape == (2, 3, 10 + 6 + 3)
    assert torch.equal(x[:, 1, :10], state) and torch.equal(x[:, 1, 10:16], obs[:, 1])
    assert torch.equal(x[:, 1, 16:], torch.tensor([0.0, 1.0, 0.0]).expand(2, 3))
    assert value_input(obs, state, "state").concatenated().shape == (2, 3, 10 + 3)


def test_an_mlp_on_factored_agent_inputs_equals_it_on_the_concatenated_rows():
    torch.manual_seed(0)
    inputs = AgentInputs(torch.randn(7, 5, 10), torch.randn(7, 5, 3, 4))  # [T, B, S], [T, B, N, D]
    for hidden in ((8, 8), ()):
        mlp = MLP(14, 2, hidden, "relu", layer_norm=bool(hidden))
        expected = mlp(inputs.concatenated())
        assert torch.allclose(mlp.forward_agents(inputs), expected, atol=1e-5)
        assert torch.allclose(mlp.forward_agents(inputs[2:4].flatten(0, 1)), expected[2:4].flatten(0, 1), atol=1e-5)


def test_return_scale_divides_by_the_std_of_the_discounted_return_and_restarts_it_at_episode_ends():
    scale = ReturnScale(2, 1, 1, gamma=0.5)
    reward = torch.ones(2, 1, 1)
    no, yes = torch.zeros(2, dtype=torch.bool), torch.tensor([True, False])
    scale(reward, no)  # G = 1, 1
    scale(reward, yes)  # G = 1.5, 1.5; world 0 ends
    assert torch.equal(scale.running[:, 0, 0], torch.tensor([0.0, 1.5]))
    out = scale(reward, no)  # G = 1, 1.75; statistics over (1, 1, 1.5, 1.5, 1, 1.75)
    g = torch.tensor([1, 1, 1.5, 1.5, 1, 1.75], dtype=torch.float64)
    assert torch.allclose(out, reward / torch.sqrt(g.var(unbiased=False) + 1e-8).float())


def test_learning_rates_anneal_linearly_with_the_trainers_progress():
    algo = make_algorithm("samarl", SPEC, {**SAMARL_SMALL, "actor_lr": 1e-3, "critic_lr": 2e-3, "anneal_lr": True})
    algo.set_progress(0.25)
    assert algo.actor_optim.param_groups[0]["lr"] == pytest.approx(7.5e-4)
    assert algo.critic_optim.param_groups[0]["lr"] == pytest.approx(1.5e-3)
    fixed = make_algorithm("samarl", SPEC, {**SAMARL_SMALL, "anneal_lr": False})
    fixed.set_progress(0.9)
    assert fixed.actor_optim.param_groups[0]["lr"] == fixed.config.actor_lr


def test_a_late_anneal_holds_the_rate_then_falls_linearly_to_zero():
    algo = make_algorithm("samarl", SPEC, {**SAMARL_SMALL, "actor_lr": 1e-3, "anneal_lr": True, "anneal_start": 0.6})
    for progress, lr in ((0.0, 1e-3), (0.6, 1e-3), (0.8, 5e-4), (0.9, 2.5e-4), (1.0, 0.0)):
        algo.set_progress(progress)
        assert algo.actor_optim.param_groups[0]["lr"] == pytest.approx(lr, abs=1e-12), progress
    with pytest.raises(ValueError, match="anneal_start"):
        make_algorithm("samarl", SPEC, {**SAMARL_SMALL, "anneal_start": 1.0})


def test_samarl_fuses_the_paths_advantages_with_the_dominant_scene_weight():
    algo = make_algorithm("samarl", SPEC, SAMARL_SMALL)
    adv = torch.tensor([[1.0, 0.0], [1.0, 0.0], [0.0, 2.0]])  # (A_scene, A_general)
    logits = torch.tensor([[0.0, 0.0, 0.0, 0.0], [50.0, 0.0, 0.0, 0.0], [50.0, 0.0, 0.0, 0.0]])
    fused = algo.fuse_advantages(adv, {"scene_logits": logits})
    # uniform weights: w = 0.25; one-hot: w = 0.75 (fusion_weight_range)
    assert torch.allclose(fused, torch.tensor([0.25, 0.75, 2 * 0.25]), atol=1e-6)
    fixed = make_algorithm("samarl", SPEC, {**SAMARL_SMALL, "fusion": "fixed", "fusion_weight": 1.0})
    assert torch.allclose(fixed.fuse_advantages(adv, {"scene_logits": logits}), adv[:, 0])


def test_samarl_reads_the_scene_value_at_the_dominant_scene_and_trains_the_scene_head():
    algo = make_algorithm("samarl", SPEC, SAMARL_SMALL)
    obs, state = torch.randn(5, 3, 6), torch.randn(5, 10)
    values, extras = algo.critic_values(obs, state, None)
    assert values.shape == (5, 3, 2) and extras["scene_logits"].shape == (5, 3, 4)
    z = algo.critic.represent(AgentInputs(state, torch.cat([obs, torch.eye(3).expand(5, 3, 3)], -1)), None)
    heads = algo.critic.scene_value(z)
    dominant = extras["scene_logits"].argmax(-1)
    assert torch.allclose(values[..., 0], heads.gather(-1, dominant[..., None]).squeeze(-1))
    algo, _ = filled("samarl")
    metrics = algo.update()
    assert 0.0 <= metrics["scene_accuracy"] <= 1.0 and metrics["scene_loss"] > 0
    plain = make_algorithm("samarl", SPEC, {**SAMARL_SMALL, "scene_identification": False})
    values, extras = plain.critic_values(obs, state, None)
    assert values.shape == (5, 3, 2) and extras == {}


def test_samarl_relational_critic_attends_only_over_the_agents_heard():
    algo = make_algorithm("samarl", SPEC, {**SAMARL_SMALL, "relational": True})
    obs, state = torch.randn(2, 3, 6), torch.randn(2, 10)
    alone = torch.eye(3, dtype=torch.bool).expand(2, 3, 3)
    base, _ = algo.critic_values(obs, state, alone)
    changed = obs.clone()
    changed[:, 2] += 1.0  # agent 2 changes; nobody hears it
    moved, _ = algo.critic_values(changed, state, alone)
    assert torch.allclose(base[:, :2], moved[:, :2]) and not torch.allclose(base[:, 2], moved[:, 2])
    heard, _ = algo.critic_values(changed, state, torch.ones(2, 3, 3, dtype=torch.bool))
    heard_base, _ = algo.critic_values(obs, state, torch.ones(2, 3, 3, dtype=torch.bool))
    assert not torch.allclose(heard[:, 0], heard_base[:, 0])


@pytest.mark.parametrize("name", ALGOS)
def test_save_then_load_gives_identical_actions(name):
    algo, result = filled(name)
    algo.update()
    algo, result = filled(name, steps=3)  # a partly filled rollout travels too
    restored = make_algorithm(name, SPEC, SMALL_OF[name], seed=123)
    restored.load_state_dict(algo.state_dict())
    assert torch.equal(
        algo.act(result.obs, None, deterministic=True), restored.act(result.obs, None, deterministic=True)
    )
    assert torch.equal(
        algo.act(result.obs, None, deterministic=False), restored.act(result.obs, None, deterministic=False)
    )
    assert restored.rollout.t == 3


@pytest.mark.parametrize("name", ALGOS)
def test_a_run_resumed_mid_rollout_continues_exactly(tmp_path, name):
    """Split at 30 batched steps, 6 steps into the fourth rollout of 8: the stored half rollout,
    the normalisers, the schedule and the generators travel in the checkpoint."""

    def trainer(run_dir, total):
        env = SyntheticEnv(SPEC, num_envs=2, seed=0)
        cfg = TrainerConfig(
            total_env_steps=total,
            num_envs=2,
            warmup_steps=0,
            eval_interval=0,
            checkpoint_interval=0,
            seed=3,
            run_dir=str(run_dir),
            progress=False,
        )
        return Trainer(cfg, make_algorithm(name, SPEC, {**SMALL_OF[name], "anneal_lr": False}, seed=0), env)

    full = trainer(tmp_path / "full", 120)
    full.train()
    trainer(tmp_path / "split", 60).train()
    algo = make_algorithm(name, SPEC, {**SMALL_OF[name], "anneal_lr": False}, seed=0)
    resumed = Trainer.resume(tmp_path / "split", algo, SyntheticEnv(SPEC, num_envs=2, seed=0), total_env_steps=120)
    resumed.train()
    for a, b in ((full.algo.actor, algo.actor), (full.algo.critic, algo.critic)):
        assert all(torch.equal(p, q) for p, q in zip(a.parameters(), b.parameters()))
    assert torch.equal(full.algo.obs_norm.mean, algo.obs_norm.mean)
    assert torch.equal(full.algo.return_scale.running, algo.return_scale.running)
    assert full.updates == resumed.updates == 7


def test_a_rollout_checkpoint_from_before_the_extras_were_named_loads_its_topology():
    algo, _ = filled("samarl", overrides={**SAMARL_SMALL, "relational": True})  # a full rollout
    assert algo.rollout.ended, "the synthetic episodes should end inside the rollout"
    state = algo.rollout.state_dict()
    # The older form: the final topology in place of the extras dict, `last` with its topology beside obs.
    old = dict(state)
    old["ended"] = [(t, ids, o, s, g["topology"]) for t, ids, o, s, g in state["ended"]]
    old["last"] = {"obs": state["last"]["obs"], "state": state["last"]["state"], **state["last"]["extras"]}
    expected = algo.advantages_and_returns()
    algo.rollout.load_state_dict(old, algo.device)
    got = algo.advantages_and_returns()
    for a, b in zip(expected[:3], got[:3]):
        assert torch.equal(a, b)


def test_an_ended_episode_bootstraps_with_the_topology_of_its_last_step_not_the_next_episodes():
    algo = make_algorithm("samarl", SPEC, {**SAMARL_SMALL, "relational": True})
    env = SyntheticEnv(SPEC, num_envs=4, seed=1, terminate_prob=0.3)
    before, seen = env.reset(), 0
    for _ in range(SAMARL_SMALL["rollout_length"]):
        actions = algo.act(before.obs, before.state, deterministic=False)
        after = env.step(actions)
        algo.record(before, actions, after)
        for _, ids, _, _, extras in algo.rollout.ended[seen:]:
            assert torch.equal(extras["topology"], before.extras["topology"][ids])
            seen += 1
        before = after
    assert seen > 0


@pytest.mark.parametrize("name", ALGOS)
def test_a_warm_start_acts_as_the_source_with_agent_i_as_agent_i_mod_n(name, deviceless_tensors):
    source, _ = filled(name)  # its observation statistics are no longer the initial ones
    source.update()
    bigger = dataclasses.replace(SPEC, n_agents=7, state_dim=23)
    algo = make_algorithm(name, bigger, SMALL_OF[name], seed=1)
    with deviceless_tensors() as mode:
        algo.warm_start(source)
    assert not mode.found, sorted(mode.found)
    obs = torch.randn(5, 7, 6)
    ours = algo.act(obs, None, deterministic=True)
    for i in range(7):  # agent i's row, given to the source's agent i mod 3
        rows = torch.zeros(5, 3, 6)
        rows[:, i % 3] = obs[:, i]
        assert torch.allclose(ours[:, i], source.act(rows, None, deterministic=True)[:, i % 3], atol=1e-6)
    assert torch.equal(algo.actor.log_std, source.actor.log_std)
    fresh = make_algorithm(name, bigger, SMALL_OF[name], seed=1)
    for ours_p, fresh_p in zip(algo.critic.parameters(), fresh.critic.parameters()):
        assert torch.equal(ours_p, fresh_p)  # the critic starts fresh


def test_a_warm_start_refuses_another_algorithm_or_observation_size():
    source = make_algorithm("mappo", SPEC, SMALL)
    with pytest.raises(ValueError, match="cannot start from a mappo policy"):
        make_algorithm("samarl", SPEC, SAMARL_SMALL).warm_start(source)
    other = dataclasses.replace(SPEC, obs_dim=7)
    with pytest.raises(ValueError, match="6 observation .* 7"):
        make_algorithm("mappo", other, SMALL).warm_start(source)


@pytest.mark.parametrize("name", ALGOS)
def test_the_critic_warm_up_holds_the_actor_and_trains_the_critic(name):
    algo, _ = filled(name, overrides={**SMALL_OF[name], "critic_warmup_updates": 2})
    env = SyntheticEnv(SPEC, num_envs=4, seed=0)
    actor = [p.clone() for p in algo.actor.parameters()]
    critic = [p.clone() for p in algo.critic.parameters()]
    algo.update()
    collect(algo, env, 8)
    algo.update()
    assert all(torch.equal(a, b) for a, b in zip(actor, algo.actor.parameters()))
    assert not all(torch.equal(a, b) for a, b in zip(critic, algo.critic.parameters()))
    collect(algo, env, 8)
    algo.update()  # the third update moves the actor
    assert not all(torch.equal(a, b) for a, b in zip(actor, algo.actor.parameters()))
