"""Scene labels of docs/environment.md: Scenes follow their priority order."""

import torch

from samarl.env.scenes import Scene, label_scenes


def _label(clearance, age, dist):
    return label_scenes(
        torch.tensor([clearance]),
        torch.tensor([age]),
        torch.tensor([dist]),
        obstacle_range_m=25.0,
        fresh_age_s=10.0,
        d_target_m=30.0,
    ).item()


def test_stale_estimate_means_search():
    assert _label(100.0, 12.0, 40.0) == Scene.SEARCH


def test_fresh_estimate_far_away_means_tracking():
    assert _label(100.0, 1.0, 61.0) == Scene.TRACKING


def test_fresh_estimate_within_two_rings_means_encirclement():
    assert _label(100.0, 1.0, 60.0) == Scene.ENCIRCLEMENT


def test_obstacle_nearby_overrides_everything():
    assert _label(25.0, 1.0, 30.0) == Scene.OBSTACLE_AVOIDANCE
    assert _label(10.0, 50.0, 300.0) == Scene.OBSTACLE_AVOIDANCE
