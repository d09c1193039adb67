"""The action-gap diagnostic: common random numbers, its figures, and its refusals."""

import math

import pytest
import torch

import samarl
from samarl.env.scripted import ScriptedController
from samarl.diagnostics.action_gap import GapConfig, main, measure, rollout_return, summarise, variant_action


def _env_at_step(steps: int):
    env = samarl.make_env("4v2-calm", num_envs=2, seed=4, autoreset=False)
    policy = ScriptedController.for_env(env)
    obs = env.reset(seed=4).obs
    for _ in range(steps):
        obs = env.step(policy(obs)).obs
    return env, policy, obs


def test_rollouts_from_one_state_are_the_same_unless_an_action_differs():
    env, policy, obs = _env_at_step(3)
    saved = env.state_dict()
    first = rollout_return(env, policy, obs, 6, 0.99)
    env.load_state_dict(saved)
    again = rollout_return(env, policy, obs, 6, 0.99, deviate=lambda t, a: a)
    assert torch.equal(first, again)  # the sonar, currents and noise draws are shared

    def stop_agent_0(t, actions):
        actions = actions.clone()
        actions[:, 0] = 0.0
        return actions

    env.load_state_dict(saved)
    changed = rollout_return(env, policy, obs, 6, 0.99, deviate=stop_agent_0)
    assert not torch.equal(first[:, 0], changed[:, 0])


def test_variants_have_the_shape_and_range_of_the_action():
    scripted = torch.rand(3, 4, 3) * 2 - 1
    gen = torch.Generator().manual_seed(0)
    assert torch.equal(variant_action("opposite", scripted, gen), -scripted)
    assert torch.equal(variant_action("zero", scripted, gen), torch.zeros_like(scripted))
    random = variant_action("random", scripted, gen)
    assert random.shape == scripted.shape and random.abs().max() <= 1.0
    with pytest.raises(ValueError, match="unknown variant 'flip'"):
        variant_action("flip", scripted, gen)


def test_measure_reports_every_variant_and_hold_and_the_summary_pools_the_seeds():
    config = GapConfig(num_envs=2, start_step=2, horizon=4, holds=(1, 2))
    raw = [measure(config, seed=1), measure(config, seed=2)]
    keys = {"scripted"} | {f"{v}, hold {h}" for v in ("random", "zero", "opposite") for h in (1, 2)}
    assert set(raw[0]) == keys and all(t.shape == (2, 4) for t in raw[0].values())
    figures = summarise(raw)
    assert set(figures) == keys
    q = torch.cat([r["scripted"] for r in raw])
    assert figures["scripted"]["Q mean"] == pytest.approx(float(q.mean()))
    for key, row in figures.items():
        if key != "scripted":
            gap = torch.cat([r[key] for r in raw])  # [4 worlds, 4 agents]
            assert row["gap mean"] == pytest.approx(float(gap.mean()))
            assert row["P[scripted > variant]"] == pytest.approx(float((gap > 0).float().mean()))
            assert row["gap low"] <= row["gap mean"] <= row["gap high"] and math.isfinite(row["gap / |Q|"])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"num_envs": 1}, "num_envs=1"),
        ({"start_step": -1}, "start_step=-1"),
        ({"holds": ()}, "holds=()"),
        ({"holds": (0,)}, r"holds=\(0,\)"),
        ({"horizon": 3, "holds": (5,)}, "horizon=3"),
        ({"gamma": 1.5}, "gamma=1.5"),
    ],
)
def test_bad_settings_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        GapConfig(**kwargs)


def test_rollouts_that_would_reach_the_episode_end_are_refused():
    with pytest.raises(ValueError, match="must stay below the episode's 400 steps"):
        measure(GapConfig(start_step=300, horizon=100), seed=0)


@pytest.mark.parametrize(
    "argv", [["--preset", "5v5-calm"], ["--holds", "1,x"], ["--set", "reward.w_track=-1"], ["--start-step", "390"]]
)
def test_cli_refuses_bad_input_before_the_rollouts(argv, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    assert "error" in capsys.readouterr().err
