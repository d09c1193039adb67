"""Task allocation: balanced, optimal and stable under small position changes."""

import numpy as np
import torch

from samarl.comms.allocation import allocate_cluster, balanced_assignment, is_balanced, ring_slots, seat_counts


def test_seats_are_balanced():
    assert list(seat_counts(6, 4)) == [2, 2, 1, 1]
    assert list(seat_counts(4, 2)) == [2, 2]


def test_balanced_assignment_is_balanced_and_optimal():
    rng = np.random.default_rng(0)
    for _ in range(20):
        cost = rng.uniform(0, 100, size=(6, 3))
        assign, total = balanced_assignment(cost)
        assert is_balanced(assign, 3)
        # brute force over all balanced assignments
        import itertools

        best = min(
            sum(cost[i, a[i]] for i in range(6))
            for a in itertools.product(range(3), repeat=6)
            if is_balanced(np.array(a), 3)
        )
        assert np.isclose(total, best)


def test_hysteresis_keeps_the_assignment_under_small_changes():
    cost = np.array([[10.0, 50.0], [50.0, 10.0], [12.0, 40.0], [45.0, 11.0]])
    assign, changed = allocate_cluster(cost, None, 0.15)
    assert changed
    noisy = cost + np.random.default_rng(1).uniform(-2, 2, cost.shape)
    again, changed = allocate_cluster(noisy, assign, 0.15)
    assert not changed and np.array_equal(again, assign)


def test_hysteresis_gives_way_to_a_much_better_assignment():
    cost = np.array([[10.0, 50.0], [50.0, 10.0]])
    swapped = np.array([1, 0])
    assign, changed = allocate_cluster(cost, swapped, 0.15)
    assert changed and list(assign) == [0, 1]


def test_ring_slots_follow_bearing_and_count_the_group():
    target = torch.zeros(1, 1, 3)
    ang = torch.tensor([0.1, 2.2, -2.0])
    pos = torch.stack([50 * torch.cos(ang), 50 * torch.sin(ang), torch.zeros(3)], -1).unsqueeze(0)
    slot, group, phase = ring_slots(
        pos, target, torch.zeros(1, 3, dtype=torch.long), torch.ones(1, 3, dtype=torch.bool)
    )
    assert slot.tolist() == [[1, 2, 0]]
    assert group.tolist() == [[3, 3, 3]]
    assert torch.isclose(phase[0, 0], torch.tensor(-2.0))


def test_batched_enumeration_agrees_with_the_hungarian_method():
    from samarl.comms.allocation import allocate_batched, balanced_assignments

    rng = np.random.default_rng(4)
    for n, m in ((4, 2), (6, 3), (6, 2), (5, 2), (3, 3)):
        cand = balanced_assignments(n, m)
        cost = rng.uniform(0, 100, size=(16, n, m))
        assign, changed = allocate_batched(torch.as_tensor(cost), None, 0.15, cand)
        assert changed.all()
        for e in range(16):
            ref, ref_cost = balanced_assignment(cost[e])
            got = cost[e][np.arange(n), assign[e].numpy()].sum()
            assert np.isclose(got, ref_cost) and is_balanced(assign[e].numpy(), m)


def test_batched_allocation_keeps_a_good_current_assignment():
    from samarl.comms.allocation import allocate_batched, balanced_assignments

    cost = torch.tensor([[[10.0, 50.0], [50.0, 10.0], [12.0, 40.0], [45.0, 11.0]]])
    current = torch.tensor([[0, 1, 1, 0]])  # balanced but worse: 10 + 10 + 40 + 45 = 105 vs 43
    assign, changed = allocate_batched(cost, current, 0.15, balanced_assignments(4, 2))
    assert changed.item() and assign.tolist() == [[0, 1, 0, 1]]
    near = cost + 1.0
    again, changed = allocate_batched(near, assign, 0.15, balanced_assignments(4, 2))
    assert not changed.item() and torch.equal(again, assign)


def test_too_many_assignments_are_not_enumerated():
    from samarl.comms.allocation import balanced_assignments

    assert balanced_assignments(12, 4) is None  # 12!/(3!)^4 = 369600
    assert len(balanced_assignments(6, 2)) == 20
