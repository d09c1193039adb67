"""Regional task allocation at the cluster head (docs/communication.md): balanced assignment of AUVs to targets.

Each target j of a cluster with n AUVs and m targets gets floor(n/m) or ceil(n/m) AUVs. The
assignment minimises the summed estimated distance: the Hungarian method
(`scipy.optimize.linear_sum_assignment`, Kuhn 1955 / Crouse 2016) on a cost matrix whose columns
repeat each target once per seat. Hysteresis keeps the current assignment unless the optimum is
cheaper by more than a set share, so small position changes never make AUVs swap targets.

Inside a target's group the ring slots follow the AUVs' bearing around the target, so that
neighbouring AUVs take neighbouring slots and nobody crosses the ring to reach its slot.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment


def seat_counts(n_agents: int, n_targets: int) -> np.ndarray:
    """Seats per target for a balanced split: the first n % m targets get one extra."""
    base, extra = divmod(n_agents, n_targets)
    return np.array([base + (1 if j < extra else 0) for j in range(n_targets)], dtype=np.int64)


def balanced_assignment(cost: np.ndarray) -> tuple[np.ndarray, float]:
    """Optimal balanced assignment for one cluster.

    cost: [n, m] estimated cost of AUV i taking target j. Returns (target index per AUV [n], total cost).
    """
    n, m = cost.shape
    seats = seat_counts(n, m)
    columns = np.repeat(np.arange(m), seats)  # [n] target of each seat
    rows, cols = linear_sum_assignment(cost[:, columns])
    assign = np.empty(n, dtype=np.int64)
    assign[rows] = columns[cols]
    return assign, float(cost[rows, columns[cols]].sum())


def assignment_cost(cost: np.ndarray, assign: np.ndarray) -> float:
    return float(cost[np.arange(len(assign)), assign].sum())


def is_balanced(assign: np.ndarray, n_targets: int) -> bool:
    counts = np.bincount(assign, minlength=n_targets)
    return counts.max() - counts.min() <= 1


def allocate_cluster(cost: np.ndarray, current: np.ndarray | None, hysteresis: float) -> tuple[np.ndarray, bool]:
    """Re-run the assignment with hysteresis. Returns (assignment, changed)."""
    best, best_cost = balanced_assignment(cost)
    if current is None or not is_balanced(current, cost.shape[1]) or (current < 0).any():
        return best, True
    keep_cost = assignment_cost(cost, current)
    if best_cost < (1.0 - hysteresis) * keep_cost:
        return best, not np.array_equal(best, current)
    return current, False


def ring_slots(
    agent_pos: torch.Tensor, target_pos: torch.Tensor, assign: torch.Tensor, alive: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Ring slot of every AUV around its target, ordered by bearing.

    agent_pos [B, N, 3], target_pos [B, M, 3] (estimates), assign [B, N] long, alive [B, N] bool.
    Returns slot [B, N] long (0..n_j-1), group size n_j [B, N] long, and the ring phase [B, M]
    (bearing of slot 0 from its target), so slot k sits at phase + 2*pi*k/n_j.
    """
    B, N, _ = agent_pos.shape
    M = target_pos.shape[1]
    tgt = torch.gather(target_pos, 1, assign.clamp(min=0).unsqueeze(-1).expand(B, N, 3))  # [B, N, 3]
    rel = agent_pos - tgt
    bearing = torch.atan2(rel[..., 1], rel[..., 0])  # [B, N] in (-pi, pi]
    same = (assign.unsqueeze(2) == assign.unsqueeze(1)) & alive.unsqueeze(1) & alive.unsqueeze(2)  # [B, N, N]
    # rank of i among its group by bearing (ties broken by index): number of teammates "before" i
    before = (bearing.unsqueeze(1) < bearing.unsqueeze(2)) | (
        (bearing.unsqueeze(1) == bearing.unsqueeze(2))
        & (
            torch.arange(N, device=agent_pos.device).view(1, 1, N)
            < torch.arange(N, device=agent_pos.device).view(1, N, 1)
        )
    )
    slot = (before & same).sum(-1)  # [B, N]
    group = same.sum(-1).clamp(min=1)  # [B, N]
    # phase of target j: the bearing of its slot-0 AUV (any AUV of the group with slot 0)
    is_first = (slot == 0) & alive
    phase = torch.zeros(B, M, device=agent_pos.device)
    phase.scatter_reduce_(
        1, assign.clamp(min=0), torch.where(is_first, bearing, torch.zeros_like(bearing)), reduce="sum"
    )
    return slot, group, phase


_ENUMERATION_LIMIT = 5040
"""Clusters with at most this many balanced assignments are solved by enumeration (6 AUVs and 3
targets have 90, 6 and 6 have 720); larger ones fall back to the Hungarian method per world."""


def balanced_assignments(n_agents: int, n_targets: int, device: torch.device | str = "cpu") -> torch.Tensor | None:
    """Every balanced assignment of n AUVs to m targets, long [A, n] on `device`, or None when there are too many.

    Enumerated once per (n, m) by placing the multiset of seats (target j repeated seat_counts[j]
    times) in every distinct order.
    """
    seats = seat_counts(n_agents, n_targets)
    from math import factorial

    count = factorial(n_agents)
    for s in seats:
        count //= factorial(int(s))
    if count > _ENUMERATION_LIMIT:
        return None
    out: list[list[int]] = []

    def place(prefix: list[int], left: np.ndarray) -> None:
        if len(prefix) == n_agents:
            out.append(list(prefix))
            return
        for j in range(n_targets):
            if left[j] > 0:
                left[j] -= 1
                prefix.append(j)
                place(prefix, left)
                prefix.pop()
                left[j] += 1

    place([], seats.copy())
    return torch.tensor(out, dtype=torch.long, device=device)


def allocate_batched(
    cost: torch.Tensor, current: torch.Tensor | None, hysteresis: float, candidates: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """`allocate_cluster` for a batch of identical-size clusters, exactly, without a Python loop.

    cost [k, n, m]; current [k, n] long or None; candidates [A, n] from `balanced_assignments`.
    The total cost of every candidate is one gather and a sum; the optimum is its argmin. Returns
    (assignment [k, n], changed [k] bool).
    """
    k, n, m = cost.shape
    cand = candidates.to(cost.device)
    totals = torch.gather(cost.unsqueeze(1).expand(k, len(cand), n, m), 3, cand.view(1, -1, n, 1).expand(k, -1, n, 1))
    totals = totals.squeeze(-1).sum(-1)  # [k, A]
    best_cost, best = totals.min(dim=1)
    best_assign = cand[best]  # [k, n]
    if current is None:
        return best_assign, torch.ones(k, dtype=torch.bool, device=cost.device)
    counts = torch.nn.functional.one_hot(current.clamp(0, m - 1), m).sum(1)  # [k, m]
    balanced = (counts.max(1).values - counts.min(1).values <= 1) & (current >= 0).all(1)
    keep_cost = torch.gather(cost, 2, current.clamp(0, m - 1).unsqueeze(-1)).squeeze(-1).sum(-1)
    switch = ~balanced | (best_cost < (1.0 - hysteresis) * keep_cost)
    assign = torch.where(switch.unsqueeze(-1), best_assign, current)
    return assign, (assign != current).any(-1)
