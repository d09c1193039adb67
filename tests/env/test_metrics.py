"""Tracking accuracy and coverage on hand-built trajectories whose values are known."""

import torch

from samarl.env.metrics import MetricTracker, target_coverage, tracking_accuracy


def test_accuracy_counts_only_the_second_half():
    T, N = 10, 2
    dist = torch.full((T, N), 100.0)
    dist[5:, 0] = 30.0  # AUV 0 on the ring the whole second half, AUV 1 never
    assert tracking_accuracy(dist, 30.0).item() == 0.5
    dist[:5, 1] = 30.0  # first-half hits do not count
    assert tracking_accuracy(dist, 30.0).item() == 0.5


def test_hit_tolerance_is_a_quarter_of_d_target_inclusive():
    dist = torch.tensor([[37.5], [37.6], [22.5], [22.4]])  # T = 4, second half = last two steps
    assert tracking_accuracy(dist, 30.0).item() == 0.5
    assert tracking_accuracy(dist[:2].flip(0).repeat(2, 1), 30.0).item() == 0.5


def test_short_trajectory_counts_missing_steps_as_misses():
    dist = torch.full((6, 1), 30.0)  # planned 10 steps, the second half is steps 5..9, only 5 is present
    assert abs(tracking_accuracy(dist, 30.0, max_steps=10).item() - 0.2) < 1e-6


def test_coverage_of_targets():
    near = torch.tensor([[10.0, 100.0], [10.0, 100.0], [59.0, 61.0], [60.0, 10.0]])  # [T=4, M=2]
    assert target_coverage(near, 30.0).item() == 0.75


def test_tracker_matches_the_trajectory_function():
    T, B, N, M = 8, 3, 2, 1
    g = torch.Generator().manual_seed(1)
    dist = 20 + 20 * torch.rand(T, B, N, generator=g)
    tracker = MetricTracker(B, N, M, ("track",), 30.0, T, 1.0, torch.device("cpu"), capacity_bps=1000.0)
    for t in range(T):
        tracker.update(
            torch.full((B,), t),
            dist[t],
            dist[t].min(-1, keepdim=True).values,
            torch.full((B,), 5.0),
            torch.zeros(B, N, dtype=torch.bool),
            torch.ones(B, N),
            torch.ones(B, N, 1),
            torch.zeros(B),
            torch.zeros(B),
            torch.zeros(B),
            torch.zeros(B),
        )
    out = tracker.summarize(torch.arange(B))
    expected = torch.stack([tracking_accuracy(dist[:, b], 30.0) for b in range(B)])
    assert torch.allclose(out["accuracy"], expected)
    assert torch.allclose(out["return"], torch.full((B,), float(T)))
    assert torch.all(out["min_spacing_m"] == 5.0)


def test_dead_auv_scores_misses():
    tracker = MetricTracker(1, 2, 1, ("track",), 30.0, 2, 1.0, torch.device("cpu"), capacity_bps=1000.0)
    for t in range(2):
        tracker.update(
            torch.tensor([t]),
            torch.tensor([[30.0, float("inf")]]),
            torch.tensor([[0.0]]),
            torch.tensor([5.0]),
            torch.zeros(1, 2, dtype=torch.bool),
            torch.zeros(1, 2),
            torch.zeros(1, 2, 1),
            torch.zeros(1),
            torch.zeros(1),
            torch.zeros(1),
            torch.zeros(1),
        )
    assert tracker.summarize(torch.tensor([0]))["accuracy"].item() == 0.5
