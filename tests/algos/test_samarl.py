"""SA-MARL: the four steps, the fusion, the ablations, masks, updates and checkpoints."""

import pytest
import torch
import torch.nn.functional as F

from samarl.algos.core.synthetic import SyntheticEnv
from samarl.algos.registry import algorithm_config, make_algorithm
from samarl.algos.samarl import GENERAL, SAMARL, SCENE, read_paths
from samarl.env.config import ConfigError
from samarl.env.spec import EXTRAS, EnvSpec
from stepping import collect

SPEC = EnvSpec(n_agents=3, obs_dim=6, state_dim=10, act_dim=2, n_scenes=4, episode_limit=5, extras=tuple(EXTRAS))
SMALL = {
    "batch_size": 32,
    "buffer_size": 500,
    "hidden": [32, 32],
    "latent_dim": 16,
    "encoder_hidden": [32],
    "critic_dim": 16,
    "n_heads": 2,
    "critic_hidden": [32],
}


def filled(overrides=None, spec=SPEC, steps=20, seed=0):
    algo = make_algorithm("samarl_offpolicy", spec, {**SMALL, **(overrides or {})}, seed=seed)
    env = SyntheticEnv(spec, num_envs=4, seed=seed)
    before = collect(algo, env, steps)
    return algo, before


def snapshot(module):
    return [p.detach().clone() for p in module.parameters()]


def changed(before, module):
    return [not torch.equal(a, b) for a, b in zip(before, module.parameters())]


def critic_inputs(b=5, seed=0):
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(b, 3, 6, generator=g)
    state = torch.randn(b, 10, generator=g)
    actions = torch.rand(b, 3, 2, generator=g) * 2 - 1
    return obs, state, actions


def all_values(algo, obs, state, actions, topology):
    with torch.no_grad():
        return algo.critic.values(algo.critic.represent(obs, state), actions, topology)  # [4, B, N, K]


def perturb_agent(obs, actions, j):
    obs, actions = obs.clone(), actions.clone()
    obs[:, j] += 1.0
    actions[:, j] = -actions[:, j]
    return obs, actions


# ---------------------------------------------------------------------------- updates and checkpoints


@pytest.mark.parametrize("rule", ["td3", "sac"])
def test_one_update_changes_every_network_and_reports_finite_losses(rule):
    algo, _ = filled({"update_rule": rule})
    nets = {"actor": algo.actor, "critic": algo.critic, "critic_target": algo.critic_target}
    before = {k: snapshot(m) for k, m in nets.items()}
    metrics = algo.update()
    assert {"critic_loss", "critic_td_loss", "scene_loss", "actor_loss", "fusion_weight_mean"} <= set(metrics)
    assert all(torch.isfinite(torch.tensor(v)) for v in metrics.values()), metrics
    for name, module in nets.items():
        assert all(changed(before[name], module)), name
    assert algo.updates == 1


def test_sac_tunes_its_temperature_and_td3_delays_the_actor():
    sac, _ = filled({"update_rule": "sac"})
    alpha0 = sac.alpha().item()
    assert "alpha" in sac.update() and sac.alpha().item() != alpha0
    td3, _ = filled({"update_rule": "td3", "policy_delay": 2})
    assert "actor_loss" in td3.update()
    actor = snapshot(td3.actor)
    assert "actor_loss" not in td3.update() and not any(changed(actor, td3.actor))


@pytest.mark.parametrize("overrides", [{}, {"update_rule": "sac"}, {"fusion": "learned"}])
def test_save_then_load_gives_identical_actions_and_updates(overrides):
    algo, result = filled(overrides, seed=3)
    for _ in range(3):
        algo.update()
    clone = make_algorithm("samarl_offpolicy", SPEC, {**SMALL, **overrides}, seed=77)
    clone.load_state_dict(algo.state_dict())
    for deterministic in (True, False):
        assert torch.equal(
            clone.act(result.obs, None, deterministic=deterministic),
            algo.act(result.obs, None, deterministic=deterministic),
        )
    assert clone.update() == algo.update()


def test_losses_stay_finite_over_many_updates():
    algo, _ = filled({"update_rule": "sac"}, steps=40)
    for _ in range(40):
        metrics = algo.update()
    assert all(torch.isfinite(torch.tensor(v)) for v in metrics.values()), metrics


# ---------------------------------------------------------------------------- the four steps


def test_scene_weights_are_a_softmax_over_the_env_scenes_and_the_dominant_scene_is_their_argmax():
    algo, _ = filled()
    obs, state, _ = critic_inputs()
    weights = algo.identify_scenes(obs, state)
    assert weights.shape == (5, 3, 4)
    assert torch.allclose(weights.sum(-1), torch.ones(5, 3)) and (weights >= 0).all()
    logits = algo.critic.identify_scene(algo.critic.represent(obs, state))
    assert torch.equal(weights.argmax(-1), logits.argmax(-1))


def test_scene_loss_is_weighted_cross_entropy_over_labelled_agents_only():
    algo, _ = filled({"scene_loss_weight": 0.3})
    logits = torch.randn(4, 3, 4)
    labels = torch.tensor([[0, 1, -1], [3, -1, 2], [1, 1, 1], [-1, -1, -1]])
    keep = labels >= 0
    expected = 0.3 * F.cross_entropy(logits[keep], labels[keep])
    assert torch.allclose(algo.scene_identification_loss(logits, labels), expected)
    assert algo.scene_identification_loss(logits, torch.full((4, 3), -1)).item() == 0.0


def test_the_auxiliary_loss_teaches_the_scene_head_the_labels():
    algo, _ = filled({"scene_loss_weight": 1.0, "critic_lr": 3e-3})
    batch = algo.sample()
    for _ in range(200):
        loss, metrics = algo.critic_loss(batch)
        algo.critic_optim.zero_grad()
        loss.backward()
        algo.critic_optim.step()
    assert metrics["scene_accuracy"] > 0.9


def test_scene_critic_is_read_at_the_dominant_scene_head_and_general_at_its_output():
    q = torch.randn(4, 2, 3, 4)
    scene = torch.tensor([[0, 3, 1], [2, 2, 0]])
    q_scene, q_general = read_paths(q, scene)
    for b in range(2):
        for i in range(3):
            assert torch.equal(q_scene[:, b, i], q[SCENE, b, i, scene[b, i]])
            assert torch.equal(q_general[:, b, i], q[GENERAL, b, i, 0])


@pytest.mark.parametrize("rule", ["td3", "sac"])
def test_td_targets_use_the_target_scene_head_the_twin_minimum_and_stop_at_termination(rule):
    algo, _ = filled({"update_rule": rule})
    with torch.no_grad():
        algo.critic.scene_head.weight.neg_()  # online and target heads now disagree
    batch = algo.sample()
    batch.terminated[:4] = True
    state = algo.generator.get_state()
    y_scene, y_general = algo.td_targets(batch)
    algo.generator.set_state(state)  # replay the same smoothing noise
    with torch.no_grad():
        a_next, log_prob = algo.target_actions(batch.next_obs)
        z = algo.critic_target.represent(batch.next_obs, batch.next_state)
        scene = algo.critic_target.identify_scene(z).argmax(-1)
        q = algo.critic_target.values(z, a_next, batch.extras["next_topology"])
        bonus = -algo.alpha() * log_prob if rule == "sac" else 0.0  # SAC's entropy term, in both paths
    q_scene = q[SCENE].gather(-1, scene[None, ..., None].expand(2, 32, 3, 1))[..., 0].min(0).values + bonus
    q_general = q[GENERAL, ..., 0].min(0).values + bonus
    live = (~batch.terminated).float()[:, None]
    assert torch.allclose(y_scene, batch.extras["reward_scene"] + 0.95 * live * q_scene, atol=1e-6)
    assert torch.allclose(y_general, batch.extras["reward_general"] + 0.95 * live * q_general, atol=1e-6)
    assert torch.allclose(y_scene[:4], batch.extras["reward_scene"][:4]) and torch.allclose(
        y_general[:4], batch.extras["reward_general"][:4]
    )


def test_the_critic_and_target_are_one_ensemble_of_four_members():
    algo, _ = filled()
    obs, state, actions = critic_inputs()
    q = all_values(algo, obs, state, actions, torch.ones(5, 3, 3, dtype=torch.bool))
    assert q.shape == (4, 5, 3, 4)
    assert algo.critic.embed.n_members == algo.critic.attention.n_members == algo.critic.heads.n_members == 4
    assert not torch.allclose(q[0], q[1]) and not torch.allclose(q[2], q[3])  # twins differ


def test_actor_loss_does_not_touch_the_critic_weights():
    algo, _ = filled()
    loss, _, _ = algo.actor_loss(algo.sample())
    loss.backward()
    assert all(p.grad is None for p in algo.critic.parameters())
    assert all(p.grad is not None for p in algo.actor.parameters())


# ---------------------------------------------------------------------------- fusion


def test_dominant_fusion_maps_uniform_weights_to_the_low_end_and_one_hot_to_the_high_end():
    algo, _ = filled({"fusion_weight_range": [0.2, 0.9]})
    uniform = torch.full((2, 3, 4), 0.25)
    one_hot = F.one_hot(torch.tensor([[0, 1, 2], [3, 3, 0]]), 4).float()
    assert torch.allclose(algo.fusion_weight(uniform), torch.full((2, 3), 0.2))
    assert torch.allclose(algo.fusion_weight(one_hot), torch.full((2, 3), 0.9))


@pytest.mark.parametrize("fusion", ["dominant", "fixed", "learned"])
def test_fusion_weight_is_in_the_unit_interval(fusion):
    algo, _ = filled({"fusion": fusion, "fusion_weight_range": [0.0, 1.0]})
    if fusion == "learned":
        with torch.no_grad():
            algo.fusion_gate.weight.fill_(50.0)
            algo.fusion_gate.bias.fill_(-20.0)
    g = torch.Generator().manual_seed(0)
    weights = (torch.randn(200, 3, 4, generator=g) * 10).softmax(-1)
    w = algo.fusion_weight(weights)
    assert w.shape == (200, 3) and (w >= 0).all() and (w <= 1).all()
    _, w_batch, _ = algo.actor_loss(algo.sample())
    assert (w_batch >= 0).all() and (w_batch <= 1).all()


def test_learned_fusion_gate_is_trained_by_the_actor_loss():
    algo, _ = filled({"fusion": "learned"})
    gate = snapshot(algo.fusion_gate)
    algo.update()
    assert all(changed(gate, algo.fusion_gate))


def _perturb_members(critic, members, scale=0.5, seed=0):
    """Add noise to the chosen ensemble members of every critic layer after the encoder."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for part in (critic.embed, critic.attention, critic.heads):
            for p in part.parameters():
                p[members] += scale * torch.randn(p[members].shape, generator=g)


def _actor_gradient(algo, batch):
    algo.actor.zero_grad()
    loss, _, _ = algo.actor_loss(batch)
    loss.backward()
    return [p.grad.clone() for p in algo.actor.parameters()]


@pytest.mark.parametrize(("w", "left_out", "kept"), [(0.0, SCENE, GENERAL), (1.0, GENERAL, SCENE)])
def test_a_fixed_weight_of_zero_or_one_leaves_one_critic_out_of_the_actor_loss(w, left_out, kept):
    """w = 0: the scene critic has no say in the actor's gradient; w = 1: the general critic none."""
    for rule in ("td3", "sac"):
        algo, _ = filled({"fusion": "fixed", "fusion_weight": w, "update_rule": rule})
        batch = algo.sample()
        state = algo.generator.get_state()
        grad = _actor_gradient(algo, batch)
        _perturb_members(algo.critic, left_out)
        algo.generator.set_state(state)
        assert all(torch.allclose(a, b) for a, b in zip(grad, _actor_gradient(algo, batch))), rule
        _perturb_members(algo.critic, kept)
        algo.generator.set_state(state)
        assert not all(torch.allclose(a, b) for a, b in zip(grad, _actor_gradient(algo, batch))), rule


# ---------------------------------------------------------------------------- ablations and masks


def test_without_scene_identification_there_is_no_head_no_auxiliary_loss_and_one_scene_head():
    algo, _ = filled({"scene_identification": False, "fusion_weight": 0.3})
    assert algo.critic.scene_head is None and algo.critic_target.scene_head is None
    metrics = algo.update()
    assert metrics["scene_loss"] == 0.0 and "scene_accuracy" not in metrics
    obs, state, actions = critic_inputs()
    assert all_values(algo, obs, state, actions, torch.ones(5, 3, 3, dtype=torch.bool)).shape == (4, 5, 3, 1)
    assert metrics["fusion_weight_mean"] == pytest.approx(0.3)
    with_id, _ = filled()
    assert with_id.critic.scene_head is not None and with_id.update()["scene_loss"] > 0.0


def test_a_task_without_scene_labels_runs_without_scene_identification():
    spec = EnvSpec(
        n_agents=3,
        obs_dim=6,
        state_dim=10,
        act_dim=2,
        n_scenes=0,
        episode_limit=5,
        extras=("reward_scene", "reward_general"),
    )
    algo, _ = filled(spec=spec)
    assert algo.critic.scene_head is None
    metrics = algo.update()
    assert metrics["scene_loss"] == 0.0 and metrics["fusion_weight_mean"] == pytest.approx(0.5)


def test_without_relational_attention_other_agents_do_not_change_an_agents_values():
    algo, _ = filled({"relational": False})
    obs, state, actions = critic_inputs()
    everyone = torch.ones(5, 3, 3, dtype=torch.bool)
    q = all_values(algo, obs, state, actions, everyone)
    obs2, actions2 = perturb_agent(obs, actions, j=2)
    q2 = all_values(algo, obs2, state, actions2, everyone)
    assert torch.allclose(q[:, :, :2], q2[:, :, :2])
    assert not torch.allclose(q[:, :, 2], q2[:, :, 2])


def test_with_relational_attention_another_agents_action_changes_an_agents_value():
    algo, _ = filled()
    obs, state, actions = critic_inputs()
    everyone = torch.ones(5, 3, 3, dtype=torch.bool)
    other = actions.clone()
    other[:, 2] = -other[:, 2]
    q, q2 = all_values(algo, obs, state, actions, everyone), all_values(algo, obs, state, other, everyone)
    assert not torch.allclose(q[:, :, 0], q2[:, :, 0]) and not torch.allclose(q[:, :, 1], q2[:, :, 1])


def test_agents_that_do_not_hear_j_are_not_changed_by_j():
    algo, _ = filled()
    obs, state, actions = critic_inputs()
    topology = torch.eye(3, dtype=torch.bool).expand(5, 3, 3).clone()
    topology[:, 1, 2] = True  # only agent 1 hears agent 2
    obs2, actions2 = perturb_agent(obs, actions, j=2)
    q, q2 = all_values(algo, obs, state, actions, topology), all_values(algo, obs2, state, actions2, topology)
    assert torch.allclose(q[:, :, 0], q2[:, :, 0])  # agent 0 does not hear 2
    assert not torch.allclose(q[:, :, 1], q2[:, :, 1])  # agent 1 does


def test_the_critic_loss_uses_the_stored_topology():
    algo, _ = filled()
    batch = algo.sample()
    loss, _ = algo.critic_loss(batch)
    batch.extras["topology"] = ~batch.extras["topology"] | torch.eye(3, dtype=torch.bool)
    assert loss.item() != algo.critic_loss(batch)[0].item()


# ---------------------------------------------------------------------------- configuration


def test_config_comes_from_the_toml_file_with_overrides():
    cfg = algorithm_config("samarl_offpolicy", {"fusion": "fixed", "fusion_weight": 0.0})
    assert cfg.fusion == "fixed" and cfg.fusion_weight == 0.0 and cfg.update_rule == "sac"
    assert isinstance(make_algorithm("samarl_offpolicy", SPEC, SMALL), SAMARL)


def test_bad_hyperparameters_fail_with_the_field_name():
    with pytest.raises(ConfigError, match="fusion_weight_range"):
        algorithm_config("samarl_offpolicy", {"fusion_weight_range": [0.8, 0.2]})
    with pytest.raises(ConfigError, match="n_heads"):
        algorithm_config("samarl_offpolicy", {"critic_dim": 30, "n_heads": 4})
    with pytest.raises(ConfigError, match="fusion"):
        algorithm_config("samarl_offpolicy", {"fusion": "average"})


# ---------------------------------------------------------------------------- learning (slow)


@pytest.mark.slow
def test_samarl_beats_the_random_policy_on_simple_spread(tmp_path):
    """About 2-4 min on one core: 30k environment steps of 8 copies, one update per batched step."""
    pytest.importorskip("mpe2")
    from samarl.algos.core.trainer import Trainer, TrainerConfig, evaluate_returns
    from samarl.env.mpe import make_mpe_env
    from samarl.experiments.mpe_check import UniformPolicy

    env, eval_env = make_mpe_env(num_envs=8, seed=0), make_mpe_env(num_envs=10, seed=10_000)
    algo = make_algorithm("samarl_offpolicy", env.spec, {"buffer_size": 30_000}, seed=0)
    cfg = TrainerConfig(
        total_env_steps=30_000,
        num_envs=8,
        warmup_steps=2_500,
        updates_per_step=1,
        eval_interval=0,
        checkpoint_interval=0,
        run_dir=str(tmp_path),
        progress=False,
    )
    Trainer(cfg, algo, env).train()
    learned = evaluate_returns(eval_env, algo, 20, seed=10_000)["return_mean"]
    random_policy = evaluate_returns(eval_env, UniformPolicy(2, 0), 20, seed=10_000)["return_mean"]
    assert learned > random_policy + 3.0, (learned, random_policy)


@pytest.mark.slow
def test_samarl_beats_the_random_policy_on_4v2_calm(tmp_path):
    """About 2-4 min on one core: 12k environment steps of 16 worlds, one update per batched step;
    evaluated on 10 worlds from seeds disjoint from training with the deterministic policy.
    Standing still passes this bar too: at this budget what SA-MARL learns is not to crash, which
    shows only where its untrained policy crashed (docs/sa-marl-offpolicy.md, "Short runs")."""
    import samarl
    from samarl.algos.core.trainer import Trainer, TrainerConfig
    from samarl.experiments.evaluate import run_episodes

    env = samarl.make_env("4v2-calm", num_envs=16, seed=0, autoreset=True)
    eval_env = samarl.make_env("4v2-calm", num_envs=10, seed=1_000_000)
    algo = make_algorithm("samarl_offpolicy", env.spec, {"buffer_size": 12_000}, seed=0)
    cfg = TrainerConfig(
        total_env_steps=12_000,
        num_envs=16,
        warmup_steps=2_000,
        updates_per_step=1,
        eval_interval=0,
        checkpoint_interval=0,
        run_dir=str(tmp_path),
        progress=False,
    )
    Trainer(cfg, algo, env).train()
    learned, _ = run_episodes(eval_env, lambda obs: algo.act(obs, None, deterministic=True), seed=1_000_000)
    gen = torch.Generator().manual_seed(0)
    random_policy, _ = run_episodes(
        eval_env, lambda obs: torch.rand(obs.shape[:-1] + (3,), generator=gen) * 2 - 1, seed=1_000_000
    )
    assert learned["return"].mean() > random_policy["return"].mean() + 300.0, (
        learned["return"],
        random_policy["return"],
    )
    assert learned["collisions"].mean() < 0.5 * random_policy["collisions"].mean()
