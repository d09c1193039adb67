"""The imitation diagnostic: every actor's differentiable action is the one its algorithm evaluates,
the regression learns, and SA-MARL's actor can hold the scripted controller's tracking."""

from __future__ import annotations

import pytest
import torch

import samarl
from samarl.algos.registry import ALGORITHMS, make_algorithm
from samarl.env.scripted import ScriptedController
from samarl.diagnostics.imitation import (
    ImitationConfig,
    _collect,
    _fit,
    actor_action,
    actor_only,
    check_finetune,
    finetune,
    imitate,
    imitation_loss,
)


@pytest.mark.parametrize("name", sorted(ALGORITHMS))
def test_the_fitted_action_is_the_evaluated_one(name):
    """The regression fits `actor_action`; evaluation runs `act(deterministic=True)`. They must be
    the same action (up to the clip to [-1, 1] of the unsquashed Gaussian actors)."""
    env = samarl.make_env("4v2-calm", num_envs=3, seed=0)
    obs = env.reset(seed=0).obs
    algo = make_algorithm(name, env.spec, actor_only(name), seed=0)
    # Push the actors' outputs away from zero so the clip matters for the unsquashed ones.
    with torch.no_grad():
        for p in algo.actor.parameters():
            p.mul_(30.0)
    fitted = actor_action(algo.actor, obs)
    assert fitted.requires_grad
    evaluated = algo.act(obs, None, deterministic=True)
    torch.testing.assert_close(fitted.detach().clamp(-1.0, 1.0), evaluated)


def test_an_unknown_actor_is_refused():
    with pytest.raises(TypeError, match="Linear"):
        actor_action(torch.nn.Linear(3, 3), torch.zeros(1, 2, 1))


@pytest.mark.parametrize(
    "field, value",
    [
        ("rounds", 0),
        ("num_envs", 0),
        ("epochs", -1),
        ("lr", 0.0),
        ("lr", float("nan")),
        ("critic_warmup_steps", -1),
        ("finetune_steps", -5),
    ],
)
def test_a_bad_setting_names_itself(field, value):
    with pytest.raises(ValueError, match=field):
        ImitationConfig(**{field: value})


def test_an_unknown_algorithm_is_refused():
    with pytest.raises(ValueError, match="unknown algorithm 'ppo'"):
        imitate("ppo", seed=0)


@pytest.mark.parametrize("name", ["mappo", "maa3c"])
def test_fine_tuning_refuses_the_on_policy_algorithms(name):
    with pytest.raises(ValueError, match=f"off-policy algorithms only, not '{name}'"):
        check_finetune(name, ImitationConfig(finetune_steps=100))
    check_finetune(name, ImitationConfig())  # imitation alone runs every algorithm


def test_the_critic_phase_leaves_the_actor_and_the_second_phase_trains_it():
    """Phase 1 updates the critic with the actor's learning rate at 0; phase 2 updates both, and
    the configured learning rate is back afterwards."""
    env = samarl.make_env("4v2-calm", num_envs=4, seed=0, autoreset=True)
    algo = make_algorithm(
        "samarl_offpolicy", env.spec, {"buffer_size": 1_000, "batch_size": 32}, seed=0
    )  # updates from step 8
    actor0 = {k: v.clone() for k, v in algo.actor.state_dict().items()}
    critic0 = {k: v.clone() for k, v in algo.critic.state_dict().items()}

    def moved(before, module) -> bool:
        return any(not torch.equal(before[k], v) for k, v in module.state_dict().items())

    finetune(algo, env, ImitationConfig(critic_warmup_steps=200), seed=0)
    assert not moved(actor0, algo.actor) and moved(critic0, algo.critic)
    finetune(algo, env, ImitationConfig(finetune_steps=200), seed=0)
    assert moved(actor0, algo.actor)
    assert [g["lr"] for g in algo.actor_optim.param_groups] == [algo.config.actor_lr]


def test_the_regression_fits_rows_it_did_not_see():
    """Fitted on one set of worlds' scripted steps, the actor's error on other worlds' falls to a
    fraction of the untrained actor's."""
    env = samarl.make_env("4v2-calm", num_envs=8, seed=0, autoreset=True)
    expert = ScriptedController.for_env(env)
    obs, labels, _ = _collect(env, expert, None, env.reset(seed=0), steps=60)
    held_env = samarl.make_env("4v2-calm", num_envs=4, seed=1, autoreset=True)
    held_obs, held_labels, _ = _collect(held_env, expert, None, held_env.reset(seed=1), steps=60)
    algo = make_algorithm("samarl_offpolicy", env.spec, actor_only("samarl_offpolicy"), seed=0)

    def held_error() -> float:
        with torch.no_grad():
            return float(imitation_loss(algo.actor, held_obs, held_labels, env.n_agents))

    before = held_error()
    _fit(
        algo.actor,
        torch.optim.Adam(algo.actor.parameters(), lr=1e-3),
        obs,
        labels,
        env.n_agents,
        epochs=8,
        batch_size=256,
        generator=torch.Generator().manual_seed(0),
    )
    assert held_error() < 0.5 * before


@pytest.mark.slow
def test_samarls_actor_imitates_the_scripted_controller_on_4v2_calm():
    """About 1 min on one core. The default diagnostic (4 DAgger rounds of 400 steps x 16 worlds):
    the imitating actor must track at least 0.8 as often as the scripted controller on the same 20
    worlds; docs/sa-marl-offpolicy.md has every algorithm's and seed's figures (0.917 against 0.929 for
    SA-MARL seed 0). The regression's last loss was 0.0015-0.0019 in all 24 runs at 4v2-calm
    there; on round 0's rows of seed 0 a zero action scores 0.098 and the untrained actors
    0.098-0.116. (The loss need not fall from round to round: each DAgger round adds the states
    the fitted actor drifts into, which are harder to fit.)"""
    result = imitate("samarl", seed=0)
    assert result["imitation"]["accuracy"] >= 0.8 * result["scripted"]["accuracy"]
    assert result["losses"][-1] < 0.01


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--set", "reward.w_trak=2"], "reward.w_trak: unknown key"),
        (["--preset", "5v2"], "unknown preset '5v2'"),
        (["--rounds", "0"], "rounds = 0 must be at least 1"),
        (["--seeds", "0,a"], "comma-separated integers"),
        (["--algo", "mappo", "--finetune-steps", "10"], "off-policy algorithms only, not 'mappo'"),
        (["--algo-set", "actor_rl=1e-4"], "actor_rl"),
        (["--updates-per-step", "0"], "updates_per_step = 0.0 must be a positive finite number"),
        (["--algo", "dsbm", "--algo-set", "n_step=3"], "n_step"),
    ],
)
def test_the_command_refuses_bad_input_before_any_work(argv, message, capsys):
    from samarl.diagnostics.imitation import main

    with pytest.raises(SystemExit):
        main(argv)
    assert message in capsys.readouterr().err


def _critic_probe():
    from samarl.diagnostics import critic_probe

    return critic_probe


def test_the_critic_probes_returns_restart_at_each_episode_end():
    """samarl.diagnostics.critic_probe's G_t = r_t + gamma G_{t+1}, cut where an episode ends."""
    probe = _critic_probe()
    reward = torch.tensor([[1.0], [2.0], [4.0], [8.0]])  # [T, B = 1]
    done = torch.tensor([[False], [True], [False], [False]])
    returns = probe.discounted_returns(reward, done, gamma=0.5)
    torch.testing.assert_close(returns, torch.tensor([[1.0 + 0.5 * 2.0], [2.0], [4.0 + 0.5 * 8.0], [8.0]]))


def test_the_critic_probe_counts_a_row_complete_only_with_its_horizon_ahead_or_a_termination():
    """Two worlds, 6 steps, a phase cut after step 3 (in both): world 0 also terminates after step 1
    and is truncated after step 5; world 1 runs from the cut to the end of the buffer."""
    from types import SimpleNamespace

    probe = _critic_probe()
    t, b = 6, 2
    terminated = torch.zeros(t, b, dtype=torch.bool)
    truncated = torch.zeros(t, b, dtype=torch.bool)
    terminated[1, 0] = True
    truncated[5, 0] = True
    storage = {"reward": torch.ones(t * b, 1), "terminated": terminated.reshape(-1), "truncated": truncated.reshape(-1)}
    algo = SimpleNamespace(
        buffer=SimpleNamespace(size=t * b, storage=storage),
        spec=SimpleNamespace(n_agents=1),
        config=SimpleNamespace(gamma=1.0, n_step=1),
    )
    returns, complete = probe.buffer_returns(algo, num_envs=b, cuts=[4 * b], horizon=3)
    returns, complete = returns.view(t, b), complete.view(t, b)
    # world 0: steps 0-1 end in a termination (2, 1 steps left: complete all the same); 2-3 at the cut
    # (2, 1 steps left), 4-5 at the truncation (2, 1)
    assert complete[:, 0].tolist() == [True, True, False, False, False, False]
    assert returns[:, 0].tolist() == [2.0, 1.0, 2.0, 1.0, 2.0, 1.0]
    # world 1: steps 0-3 end at the cut (4, 3, 2, 1 left), steps 4-5 at the buffer's end (2, 1 left)
    assert complete[:, 1].tolist() == [True, True, False, False, False, False]
    assert returns[:, 1].tolist() == [4.0, 3.0, 2.0, 1.0, 2.0, 1.0]


def test_the_critic_probes_advantage_form_is_the_value_at_the_policys_action():
    from samarl.env.spec import EXTRAS, EnvSpec

    probe = _critic_probe()
    spec = EnvSpec(n_agents=3, obs_dim=4, state_dim=5, act_dim=2, n_scenes=4, episode_limit=10, extras=tuple(EXTRAS))
    critic = probe.AdvantageCritic(spec, (8,))
    state = torch.randn(6, 5)
    reference = probe.joint_actions(torch.rand(6, 3, 2) * 2 - 1)
    other = probe.joint_actions(torch.rand(6, 3, 2) * 2 - 1)
    with torch.no_grad():
        torch.testing.assert_close(critic(state, reference, reference), critic.v(state, 3))
        gap = critic(state, other, reference) - critic(state, reference, reference)
        torch.testing.assert_close(gap, critic.a(state, other) - critic.a(state, reference))
    assert not torch.allclose(gap, torch.zeros_like(gap))
