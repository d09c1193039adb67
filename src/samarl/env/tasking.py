"""The cluster heads' task allocation over the batched worlds: who follows which target, on which
ring slot (the paper's Local_task), and what an AUV does when the decision reaches it.

The heads plan from what they know (`Network.head_view`): the members' positions as last heard,
the members they believe alive, and their fused estimate of every target (`target_estimates`).
The plan is a balanced Hungarian assignment per cluster with hysteresis (docs/communication.md:
task allocation), solved for all complete clusters of a batch at once and per world where a fault
left a cluster short. These functions read and write `env.worlds`; `TrackingScenario` calls them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import torch

from samarl.comms.allocation import allocate_batched, allocate_cluster, balanced_assignments, ring_slots
from samarl.comms.network import HeadView
from samarl.perception.tracker import track_init

if TYPE_CHECKING:
    from samarl.env.tracking_env import TrackingEnv

Estimates = tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]


def head_view(env: TrackingEnv, briefing: bool = False) -> HeadView | None:
    """What the heads know (`Network.head_view`); None under the ideal network and for
    `briefing`, the plan made before the dive, where every position is known."""
    return None if briefing else env.network.head_view()


def target_estimates(env: TrackingEnv, view: HeadView | None) -> Estimates:
    """The cluster heads' fused estimate of every target, from what the heads know (`view`,
    from `head_view`).

    Without a view (ideal network, or the briefing): the best member track, else the USV's
    hint. Acoustic network: the head's own track if it follows the target and is no older
    than the latest fix it received from its followers' detections, else that fix, else its
    own stale track, else the hint. Returns pos [B, M, 3], vel [B, M, 3], position variance
    trace [B, M] and age [B, M].
    """
    if view is None:
        return best_member_tracks(env)
    worlds = env.worlds
    B, N, M = env.num_envs, env.n_agents, env.n_targets
    rows = (env.row_base[:, :1] + view.head_of_target.clamp(min=0)).view(-1)  # (world, head) in [B * N]
    pick = lambda t: t.reshape(B * N, -1).index_select(0, rows).view(B, M, -1).squeeze(-1)  # noqa: E731  [B, N, ...]
    m = torch.arange(M, device=env.device)
    own = (pick(worlds.assignment) == m) & pick(worlds.track.initialised) & (view.head_of_target >= 0)
    own_x = pick(worlds.track.x)
    own_pos, own_vel = own_x[..., :3], own_x[..., 3:]
    # The position variance trace per AUV, then the heads' (the same sums, row by row).
    own_var = pick(torch.diagonal(worlds.track.P[..., :3, :3], dim1=-2, dim2=-1).sum(-1))
    own_age = pick(worlds.track.age_s)
    has_fix = torch.isfinite(view.fix_age_s)
    use_own = own & (~has_fix | (own_age <= view.fix_age_s))
    use_fix = ~use_own & has_fix
    hint_var = torch.full((B, M), 3 * env.cfg.episode.coarse_position_std_m**2, device=env.device)
    hint_age = worlds.step_count.float().unsqueeze(-1).expand(B, M) * env.dt
    pos = torch.where(use_own.unsqueeze(-1), own_pos, torch.where(use_fix.unsqueeze(-1), view.fix_pos, worlds.hint))
    vel = torch.where(use_own.unsqueeze(-1), own_vel, torch.zeros_like(own_vel))  # a fix has no velocity
    var = torch.where(use_own, own_var, torch.where(use_fix, 3 * view.fix_var, hint_var))
    age = torch.where(use_own, own_age, torch.where(use_fix, view.fix_age_s, hint_age))
    return pos, vel, var, age


def best_member_tracks(env: TrackingEnv) -> Estimates:
    """Per target the live member track of least variance (mean over ties), else the hint."""
    worlds = env.worlds
    B, N, M = env.num_envs, env.n_agents, env.n_targets
    var = worlds.track.P[..., 0, 0] + worlds.track.P[..., 1, 1] + worlds.track.P[..., 2, 2]  # [B, N]
    var = torch.where(worlds.alive & worlds.track.initialised, var, torch.full_like(var, float("inf")))
    best = torch.full((B, M), float("inf"), device=env.device)
    best.scatter_reduce_(1, worlds.assignment, var, reduce="amin")
    is_best = (var == torch.gather(best, 1, worlds.assignment)) & torch.isfinite(var)  # [B, N]
    weight = torch.zeros(B, M, device=env.device)
    x_sum = torch.zeros(B, M, 6, device=env.device)
    x_sum.scatter_add_(1, worlds.assignment.unsqueeze(-1).expand(B, N, 6), worlds.track.x * is_best.unsqueeze(-1))
    weight.scatter_add_(1, worlds.assignment, is_best.float())
    have = weight > 0
    x = x_sum / weight.clamp(min=1).unsqueeze(-1)
    pos = torch.where(have.unsqueeze(-1), x[..., :3], worlds.hint)
    vel = torch.where(have.unsqueeze(-1), x[..., 3:], torch.zeros_like(worlds.hint))
    age = torch.full((B, M), float("inf"), device=env.device)
    age.scatter_reduce_(
        1,
        worlds.assignment,
        torch.where(is_best, worlds.track.age_s, torch.full_like(var, float("inf"))),
        reduce="amin",
    )
    hint_var = torch.full_like(best, 3 * env.cfg.episode.coarse_position_std_m**2)
    hint_age = worlds.step_count.float().unsqueeze(-1).expand(B, M) * env.dt
    return pos, vel, torch.where(have, best, hint_var), torch.where(have, age, hint_age)


class Allocator:
    """The balanced assignment of each cluster's AUVs to its targets, with the candidate
    assignments of every cluster size cached (`balanced_assignments`)."""

    def __init__(self) -> None:
        self._candidates: dict[tuple[int, int], torch.Tensor | None] = {}

    def candidates(self, n: int, m: int, device: torch.device) -> torch.Tensor | None:
        """All balanced assignments of a cluster of n AUVs to m targets (cached), or None if too many."""
        if (n, m) not in self._candidates:
            self._candidates[(n, m)] = balanced_assignments(n, m, device)
        return self._candidates[(n, m)]

    def __call__(self, env: TrackingEnv, env_ids: torch.Tensor, force: bool = False) -> None:
        """Balanced Hungarian assignment per cluster for `env_ids`, with hysteresis.

        `force` is the launch plan, made before the dive with every position known. The plan is
        the heads' Local_task (`task_*`); an AUV acts on it at once where the network says so
        (`learns_decision_now`: everyone under the ideal network, only the heads under the
        acoustic one), the others when a Loc_Request brings it.
        """
        if len(env_ids) == 0:
            return
        worlds = env.worlds
        view = head_view(env, briefing=force)
        tgt_pos, _, tgt_var, _ = target_estimates(env, view)
        agent_pos = worlds.ego.pos if view is None else view.member_pos
        members_alive = worlds.alive if view is None else view.member_alive
        cost = torch.cdist(agent_pos[env_ids], tgt_pos[env_ids])  # [k, N, M]
        held = worlds.task_target[env_ids].cpu().numpy()
        hysteresis = 0.0 if force else env.cfg.network.allocation.hysteresis
        new = self._solve(env, cost, held, members_alive[env_ids].cpu().numpy(), hysteresis, force)
        new_t = torch.as_tensor(new, device=env.device)
        worlds.task_target[env_ids] = new_t
        slot, group, phase = ring_slots(agent_pos[env_ids], tgt_pos[env_ids], new_t, members_alive[env_ids])
        worlds.task_slot[env_ids], worlds.task_group[env_ids], worlds.task_phase[env_ids] = slot, group, phase
        adopt = torch.zeros(env.num_envs, env.n_agents, dtype=torch.bool, device=env.device)
        adopt[env_ids] = True if force else env.network.learns_decision_now(worlds.alive)[env_ids]
        # The estimates planned with: the assignment, the tracks and what the heads know are unchanged since.
        pos = torch.gather(tgt_pos, 1, worlds.task_target.unsqueeze(-1).expand(-1, -1, 3))
        std = torch.gather(tgt_var, 1, worlds.task_target).div(3).sqrt()
        phase = torch.gather(worlds.task_phase, 1, worlds.task_target)
        env.scenario.act_on(
            env, adopt, worlds.task_target, worlds.task_slot, worlds.task_group, phase, pos, std, restart=not force
        )

    def _solve(
        self,
        env: TrackingEnv,
        cost: torch.Tensor,
        held_np: np.ndarray,
        alive_np: np.ndarray,
        hysteresis: float,
        force: bool,
    ) -> np.ndarray:
        """The new target of every AUV of the k worlds, [k, N]: one batched solve per cluster over
        its complete worlds, a Hungarian solve per world where a fault left the cluster short.
        cost [k, N, M]; held_np [k, N] the targets held now; alive_np [k, N] the members alive."""
        cost_np = cost.cpu().numpy()
        cluster_np = env.cluster.cpu().numpy()
        tcluster_np = env.target_cluster.cpu().numpy()
        new = held_np.copy()
        for c in range(env.n_clusters):  # a loop over clusters and environments, never over agents
            members = np.flatnonzero(cluster_np == c)
            tgts = np.flatnonzero(tcluster_np == c)
            full = alive_np[:, members].all(1)  # worlds whose cluster is complete: one batched solve
            candidates = self.candidates(len(members), len(tgts), env.device)
            if candidates is not None and full.any():
                rows = np.flatnonzero(full)
                sub_cost = cost[rows][:, members][:, :, tgts]
                current = None
                if not force:
                    held = held_np[np.ix_(rows, members)]
                    local_held = np.searchsorted(tgts, held)
                    foreign = (local_held >= len(tgts)) | (tgts[np.minimum(local_held, len(tgts) - 1)] != held)
                    # -1: must re-plan that world. On the device of the costs: allocate_batched gathers them by it.
                    current = torch.as_tensor(np.where(foreign, -1, local_held), device=env.device)
                local, _ = allocate_batched(sub_cost, current, hysteresis, candidates)
                new[np.ix_(rows, members)] = tgts[local.cpu().numpy()]
                todo = np.flatnonzero(~full)
            else:
                todo = np.arange(len(held_np))
            for e in todo:  # incomplete clusters (faults) or very large ones: Hungarian per world
                agents = members[alive_np[e, members]]
                if len(agents) == 0:
                    continue
                c_tgts = tgts
                if len(agents) < len(c_tgts):  # fewer live AUVs than targets: take the nearest targets
                    c_tgts = c_tgts[np.argsort(cost_np[e][np.ix_(agents, c_tgts)].min(0))[: len(agents)]]
                local_current = None if force else np.searchsorted(c_tgts, held_np[e, agents])
                if local_current is not None and (
                    (local_current >= len(c_tgts)).any()
                    or (c_tgts[np.minimum(local_current, len(c_tgts) - 1)] != held_np[e, agents]).any()
                ):
                    local_current = None  # current targets are not all in this set any more
                local, _ = allocate_cluster(cost_np[e][np.ix_(agents, c_tgts)], local_current, hysteresis)
                new[e, agents] = c_tgts[local]
        return new


def act_on(
    env: TrackingEnv,
    mask: torch.Tensor,
    target: torch.Tensor,
    slot: torch.Tensor,
    group: torch.Tensor,
    phase: torch.Tensor,
    est_pos: torch.Tensor,
    est_std: torch.Tensor,
    restart: bool,
) -> None:
    """The AUVs of `mask [B, N]` act on the Local_task (target, ring slot, group, ring phase [B, N]); with
    `restart`, one whose target changed restarts its track from the head's fused estimate
    (est_pos [B, N, 3], est_std [B, N]) of its new target."""
    worlds, tracker = env.worlds, env.cfg.perception.tracker
    changed = mask & (target != worlds.assignment)
    worlds.assignment = torch.where(mask, target, worlds.assignment)
    worlds.ring_slot = torch.where(mask, slot, worlds.ring_slot)
    worlds.ring_group = torch.where(mask, group, worlds.ring_group)
    worlds.ring_phase = torch.where(mask, phase, worlds.ring_phase)
    if restart and bool(changed.any()):
        worlds.track = track_init(worlds.track, changed, est_pos, est_std, tracker)
        worlds.track.age_s[changed] = tracker.fresh_age_s
