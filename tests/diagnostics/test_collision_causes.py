"""The collision causes add up to the metric's count of AUV-steps with a collision."""

import numpy as np
import pytest

import torch

from samarl.diagnostics.collision_causes import CAUSES, collision_causes, episode_profile, main
from samarl.env.factory import make_env
from samarl.env.scripted import uniform_random_policy
from samarl.experiments.evaluate import run_episodes


def test_any_cause_is_the_metrics_collision_count_and_bounds_each_cause():
    overrides = {"episode.max_steps": 60, "episode.launch_spread_m": 3.0}  # crowded: collisions happen
    policy = lambda env: uniform_random_policy(env.device, 7)  # noqa: E731
    env = make_env("4v2-calm", num_envs=4, seed=3, overrides=overrides)
    sums = collision_causes(env, policy(env), seed=3)
    metrics, _ = run_episodes(make_env("4v2-calm", num_envs=4, seed=3, overrides=overrides), policy(env), seed=3)
    assert sums["any"] > 0
    assert sums["any"] == pytest.approx(float(np.mean(metrics["collisions"])))
    parts = [sums[c] for c in CAUSES if c != "any"]
    assert max(parts) <= sums["any"] <= sum(parts)


def test_action_statistics_of_a_constant_policy_are_its_action_and_its_saturated_components():
    env = make_env("4v2-calm", num_envs=2, seed=1, overrides={"episode.max_steps": 20})
    constant = torch.tensor([-1.0, 0.5, 0.0])
    _, actions = episode_profile(env, lambda obs: constant.expand(*obs.shape[:-1], 3), seed=1)
    assert actions["mean"] == pytest.approx([-1.0, 0.5, 0.0])
    assert actions["saturated"] == pytest.approx([1.0, 0.0, 0.0])


def test_the_command_needs_exactly_one_policy(capsys):
    with pytest.raises(SystemExit):
        main(["--preset", "4v2-calm"])
    assert "give exactly one of --run RUN and --policy" in capsys.readouterr().err
