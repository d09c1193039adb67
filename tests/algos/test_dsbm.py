"""DSBM: dynamic-switching attention, dynamic-switching resampling, early-phase reward reshaping."""

import math

import pytest
import torch

from samarl.algos.core.synthetic import SyntheticEnv
from samarl.algos.dsbm import DSBM, SwitchingResampler
from samarl.algos.registry import algorithm_config, make_algorithm
from samarl.env.spec import StepResult
from stepping import collect
from test_maac import SMALL_ATTENTION, critic_inputs, snapshot
from test_maddpg import SPEC, filled

SMALL_DSBM = {**SMALL_ATTENTION, "progress_window": 8, "shaping_steps": 200}


def record_steps(algo, steps, seed=0):
    env = SyntheticEnv(SPEC, num_envs=4, seed=seed)
    return collect(algo, env, steps)


def test_one_update_changes_parameters_and_reports_finite_losses_and_the_switches():
    algo, _ = filled("dsbm", overrides=SMALL_DSBM)
    assert isinstance(algo, DSBM)
    before = {name: snapshot(getattr(algo, name)) for name in ("actor", "critic", "critic_target")}
    metrics = algo.update()
    assert set(metrics) >= {"critic_loss", "actor_loss", "prioritised", "shaping_weight"}
    assert all(math.isfinite(v) for v in metrics.values())
    for name, params in before.items():
        assert all(not torch.equal(a, b) for a, b in zip(params, getattr(algo, name).parameters())), name


# ------------------------------------------------------------------ 1. dynamic-switching attention


def test_the_attention_switch_chooses_between_the_topology_and_the_global_view():
    """Agent 0 does not hear agent 2. With the switch held at the local view agent 2 cannot change
    Q_0; at the global view it does."""
    algo = make_algorithm("dsbm", SPEC, SMALL_DSBM)
    obs, actions = critic_inputs()
    topology = torch.ones(5, 3, 3, dtype=torch.bool)
    topology[:, 0, 2] = False
    obs2 = obs.clone()
    obs2[:, 2] += 1.0
    changes = {}
    for view, bias in (("local", -1e4), ("global", 1e4)):
        with torch.no_grad():
            algo.critic.switch.bias.fill_(bias)
            s = algo.critic.switch_weights(obs, actions, topology)
            assert torch.allclose(s, torch.full_like(s, 1.0 if view == "global" else 0.0))
            changes[view] = (
                (algo.critic(obs, actions, topology) - algo.critic(obs2, actions, topology))[:, 0].abs().max()
            )
    assert changes["local"] < 1e-6 and changes["global"] > 1e-4


def test_on_a_fully_connected_graph_both_views_coincide():
    algo = make_algorithm("dsbm", SPEC, SMALL_DSBM)
    obs, actions = critic_inputs()
    full = torch.ones(5, 3, 3, dtype=torch.bool)
    own = algo.critic.encode(obs, actions)
    local, overall, _ = algo.critic.views(own, None, full)
    assert torch.allclose(local, overall)


# ------------------------------------------------------------------ 2. dynamic-switching resampling


def test_the_resampling_switch_changes_the_sampling_distribution():
    algo = make_algorithm("dsbm", SPEC, SMALL_DSBM)
    record_steps(algo, 25)  # 100 rows
    n = len(algo.buffer)
    algo.resampler.priority[:n] = 1e-3
    algo.resampler.priority[7] = 10.0  # one row with a large TD error
    draws = {}
    for prioritised in (False, True):
        algo.resampler.prioritised = prioritised
        index, weight = algo.resampler.draw(algo.buffer, 5000, algo.generator)
        draws[prioritised] = ((index == 7).float().mean().item(), weight, index)
    uniform_share, uniform_weight, _ = draws[False]
    prioritised_share, prioritised_weight, index = draws[True]
    expected = 10.0**0.6 / (10.0**0.6 + (n - 1) * 1e-3**0.6)  # P(7) = p^a / sum p^a
    assert abs(uniform_share - 1 / n) < 0.01 and torch.all(uniform_weight == 1.0)
    assert abs(prioritised_share - expected) < 0.03
    # w_j = (n P(j))^-b / max_k w_k: 1 for the least likely rows, (P(7) / P_min)^-b for row 7
    down = (10.0 / 1e-3) ** (-0.6 * 0.4)
    assert torch.allclose(prioritised_weight, torch.where(index == 7, down, 1.0))


def test_replay_turns_prioritised_when_the_reward_stagnates_and_uniform_when_it_improves():
    resampler = SwitchingResampler(100, torch.device("cpu"), algorithm_config("dsbm", {"progress_window": 10}))
    rows = torch.arange(10)
    flat = torch.full((10, 3), -2.0)
    resampler.add(rows, flat)  # first window: nothing to compare with
    assert not resampler.prioritised
    resampler.add(rows, flat)  # no progress
    assert resampler.prioritised
    resampler.add(rows, flat * 0.5)  # reward up by half
    assert not resampler.prioritised
    resampler.add(rows, flat * 0.5 * 1.001)  # 0.1 % worse
    assert resampler.prioritised


def test_an_update_refreshes_the_priorities_of_the_rows_it_learned_from():
    algo, _ = filled("dsbm", overrides=SMALL_DSBM)
    assert torch.all(algo.resampler.priority[: len(algo.buffer)] == 1.0)  # new rows: the max priority so far
    gen_state = algo.generator.get_state()
    batch = algo.sample()
    algo.generator.set_state(gen_state)  # update() draws the same batch
    algo.update()
    touched = algo.resampler.priority[batch.index]
    assert torch.all(touched != 1.0) and torch.all(touched >= algo.config.priority_eps)


# ------------------------------------------------------------------ 3. early-phase reward reshaping


def test_the_reward_is_reshaped_in_the_early_phase_and_is_the_environments_after_it():
    algo = make_algorithm("dsbm", SPEC, SMALL_DSBM)
    record_steps(algo, 10)  # 40 of the 200 shaping steps
    lam = algo.shaping.weight()
    assert abs(lam - (1.0 - 40 / 200)) < 1e-9
    batch = algo.sample()
    stored = algo.buffer.gather(batch.index)
    phi, phi_next = algo.shaping.potential[batch.index], algo.shaping.next_potential[batch.index]
    not_terminal = (~stored.terminated).float()[:, None]
    assert torch.allclose(
        batch.reward, stored.reward + lam * (algo.config.gamma * not_terminal * phi_next - phi), atol=1e-6
    )
    assert not torch.allclose(batch.reward, stored.reward)
    record_steps(algo, 40, seed=1)  # past 200 steps
    assert algo.shaping.weight() == 0.0
    batch = algo.sample()
    assert torch.equal(batch.reward, algo.buffer.gather(batch.index).reward)


def test_the_potential_is_the_reward_of_arriving_and_zero_at_an_episodes_first_state():
    algo = make_algorithm("dsbm", SPEC, SMALL_DSBM)
    env = SyntheticEnv(SPEC, num_envs=4, seed=0)
    first = env.reset()
    actions = algo.act(first.obs, None, deterministic=False)
    second = env.step(actions)
    algo.record(first, actions, second)
    assert torch.all(algo.shaping.potential[:4] == 0.0)
    assert torch.equal(algo.shaping.next_potential[:4], second.reward)
    done = torch.tensor([True, False, True, False])
    after_reset = StepResult(**{**vars(second), "truncated": done, "terminated": torch.zeros(4, dtype=torch.bool)})
    third = env.step(actions)
    algo.record(after_reset, actions, third)
    expected = torch.where(done[:, None], 0.0, second.reward)
    assert torch.equal(algo.shaping.potential[4:8], expected)


# ------------------------------------------------------------------ checkpoints


def test_dsbm_save_then_load_gives_identical_actions_and_updates():
    algo, result = filled("dsbm", seed=2, overrides=SMALL_DSBM)
    algo.resampler.prioritised = True
    for _ in range(3):
        algo.update()
    clone = make_algorithm("dsbm", SPEC, SMALL_DSBM, seed=9)
    clone.load_state_dict(algo.state_dict())
    assert torch.equal(clone.act(result.obs, None, deterministic=True), algo.act(result.obs, None, deterministic=True))
    assert torch.equal(
        clone.act(result.obs, None, deterministic=False), algo.act(result.obs, None, deterministic=False)
    )
    assert clone.resampler.prioritised and torch.equal(clone.resampler.priority, algo.resampler.priority)
    assert clone.update() == algo.update()


@pytest.mark.slow
def test_dsbm_beats_the_random_policy_on_simple_spread(tmp_path):
    """2-7 min on one core, by load: the docs/baselines.md protocol (30k env steps, 8 envs, one
    update per batched step), seed 0."""
    pytest.importorskip("mpe2")
    from samarl.experiments.mpe_check import run_seed

    result = run_seed(
        "dsbm", 0, run_root=tmp_path, overrides={"batch_size": 256, "progress_window": 2500, "shaping_steps": 10_000}
    )
    assert result["return_mean"] > result["random_return_mean"] + 3.0, result
