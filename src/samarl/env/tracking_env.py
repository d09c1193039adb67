"""The batched multi-AUV multi-target tracking environment.

B independent worlds step side by side as [B, N, ...] tensors. One policy step, in the order of
The paper's layers (docs/architecture.md):

    actions -> execution (setpoints, PID substeps, thrust and torque, dynamics with currents)
            -> collisions -> currents and targets move
            -> perception (ego-motion, active and passive sonar)
            -> network (what every AUV receives) -> tracking filter
            -> task allocation at the cluster heads (periodic, with hysteresis)
            -> reward, scene labels, metrics, observations, global state

No Python loop runs over agents or targets inside a step; the Python cost of a step does not
grow with N. The one loop over environments is the Hungarian task allocation, which runs only
at reset, on its period and after a fault.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch

from samarl.comms.allocation import allocate_batched, allocate_cluster, balanced_assignments, ring_slots
from samarl.comms.network import HeadView, NetworkInput, NetworkOutput, cluster_of_targets, make_network
from samarl.env.config import ScenarioConfig
from samarl.env.metrics import MetricTracker
from samarl.env.observation import (
    AGE_SCALE_S,
    CLEARANCE_SCALE_M,
    CURRENT_SCALE_M_S,
    DIST_SCALE_M,
    STD_SCALE_M,
    ObservationLayout,
)
from samarl.env.reward import COMPONENTS, compute_reward
from samarl.env.scenes import N_SCENES, label_scenes
from samarl.env.spec import EnvSpec, StepResult, as_actions, batch_size, usable_device
from samarl.env.state import EnvState, from_flat, state_layout
from samarl.execution.autopilot import AutopilotState
from samarl.execution.flags import ErrorFlag, raise_flag
from samarl.execution.layer import ExecutionLayer
from samarl.perception.ego import ego_estimate
from samarl.perception.sonar import active_sonar, passive_sonar, sonar_geometry
from samarl.perception.tracker import (
    TrackState,
    from_information_form,
    information_form,
    kf_predict,
    kf_update_bearing,
    kf_update_position,
    track_init,
)
from samarl.world.auv import AUVState
from samarl.world.collisions import detect_collisions, pairwise_squared_distances, resolve_collisions
from samarl.world.currents import OceanCurrent
from samarl.world.obstacles import Obstacles
from samarl.world.targets import TargetState, step_targets
from samarl.world.tensorops import (
    as_float,
    batch_last,
    channels_first,
    constant,
    ge,
    lt,
    reshape_batch,
    reverse_dims,
    smallest_k,
)
from samarl.world.terrain import Terrain


class TrackingEnv:
    """Batched environment. Use `samarl.make_env` to build one from a preset."""

    def __init__(
        self,
        cfg: ScenarioConfig,
        num_envs: int = 1,
        device: str | torch.device = "cpu",
        seed: int | None = None,
        autoreset: bool = False,
    ):
        self.cfg = cfg
        self.num_envs = batch_size(num_envs)
        self.device = usable_device(device)
        self.autoreset = autoreset
        self.n_agents = cfg.episode.n_auvs
        self.n_targets = cfg.episode.n_targets
        self.dt = cfg.episode.dt_s
        self.max_steps = cfg.episode.max_steps
        self.arena_size = cfg.world.arena.size_m
        self.v_max = cfg.world.auv.max_speed_m_s
        self.layout = ObservationLayout(cfg.perception.k_neighbors)
        self.generator = torch.Generator(device=self.device)
        seed = int(seed) if seed is not None else int(torch.randint(2**31, (1,)).item())
        self.generator.manual_seed(seed)
        self.network = make_network(
            cfg.network,
            num_envs,
            self.n_agents,
            self.n_targets,
            self.device,
            arena_size_m=self.arena_size,
            depth_m=cfg.world.arena.depth_max_m,
            dt_s=self.dt,
            generator=self.generator,
        )
        self.network.reseed(seed)
        self.cluster = self.network.cluster  # [N]
        self.n_clusters = self.network.n_clusters
        self.target_cluster = cluster_of_targets(self.n_targets, self.n_clusters).to(self.device)  # [M]
        self.execution = ExecutionLayer(cfg.execution, cfg.world.auv)
        self.n_obstacles = cfg.world.obstacles.count_max
        self._state_layout = state_layout(self.n_agents, self.n_targets, self.n_obstacles)
        self.worlds: EnvState  # every per-world tensor, drawn by the first reset
        self.spec = EnvSpec(
            n_agents=self.n_agents,
            obs_dim=self.layout.size,
            state_dim=self._state_dim(),
            act_dim=3,
            n_scenes=N_SCENES,
            episode_limit=self.max_steps,
        )
        self.metrics = MetricTracker(
            num_envs,
            self.n_agents,
            self.n_targets,
            COMPONENTS,
            cfg.reward.d_target_m,
            self.max_steps,
            self.dt,
            self.device,
            capacity_bps=cfg.network.channel.bit_rate_bps,
        )
        self._eye3 = torch.eye(3, device=self.device)
        self._apart = (1.0 - torch.eye(self.n_agents, device=self.device))[..., None]  # [N, N, 1]: i != j
        self._row_base = torch.arange(num_envs * self.n_agents, device=self.device).view(num_envs, self.n_agents)
        self._alloc_period_steps = max(1, round(cfg.network.allocation.period_s / self.dt))
        self._failed = torch.as_tensor(cfg.episode.failed_auvs, dtype=torch.long, device=self.device)  # [F]
        self._faults_scheduled = bool(
            cfg.episode.failed_auvs or cfg.episode.failed_heads or cfg.episode.failed_followers
        )
        self._initialised = False

    # ------------------------------------------------------------------ sizes
    def _state_dim(self) -> int:
        return sum(size for _, size in self._state_layout)

    # ------------------------------------------------------------------ reset
    def reset(self, seed: int | None = None) -> StepResult:
        if seed is not None:
            self.generator.manual_seed(int(seed))
            self.network.reseed(int(seed))
        all_envs = torch.arange(self.num_envs, device=self.device)
        self._sample_worlds(all_envs, first=not self._initialised)
        self._initialised = True
        return self._observe(torch.zeros(self.num_envs, self.n_agents, device=self.device), first=True)

    def _sample_worlds(self, env_ids: torch.Tensor, first: bool) -> None:
        """Draw new worlds for `env_ids` (all of them on the first call)."""
        cfg, gen, dev = self.cfg, self.generator, self.device
        k, N, M = len(env_ids), self.n_agents, self.n_targets
        half = self.arena_size / 2.0
        terrain = Terrain.sample(cfg.world.arena, k, gen, dev)

        # Launch point per cluster, then AUVs dispersed around it (docs/environment.md: World initial placement).
        margin = min(0.6 * half, 100.0 + cfg.episode.launch_spread_m)
        launch_xy = (torch.rand(k, self.n_clusters, 2, generator=gen, device=dev) * 2 - 1) * (half - margin)
        radius = cfg.episode.launch_spread_m * torch.sqrt(torch.rand(k, N, generator=gen, device=dev))
        angle = 2 * math.pi * torch.rand(k, N, generator=gen, device=dev)
        auv_xy = launch_xy[:, self.cluster] + torch.stack([radius * torch.cos(angle), radius * torch.sin(angle)], -1)
        auv_z = -cfg.episode.launch_depth_m + 5.0 * (torch.rand(k, N, generator=gen, device=dev) * 2 - 1)
        auv_pos = torch.cat([auv_xy, auv_z.unsqueeze(-1)], -1)  # [k, N, 3]

        # Targets 100-300 m from their cluster's launch point, inside the arena and the depth band.
        lo, hi = cfg.episode.target_distance_m
        dist = lo + (hi - lo) * torch.rand(k, M, generator=gen, device=dev)
        bearing = 2 * math.pi * torch.rand(k, M, generator=gen, device=dev)
        tgt_xy = launch_xy[:, self.target_cluster] + torch.stack(
            [dist * torch.cos(bearing), dist * torch.sin(bearing)], -1
        )
        wall = cfg.world.targets.wall_margin_m
        tgt_xy = tgt_xy.clamp(-half + wall, half - wall)
        d_lo, d_hi = cfg.world.targets.depth_band_m
        tgt_z = -(d_lo + (d_hi - d_lo) * torch.rand(k, M, generator=gen, device=dev))
        tgt_pos = torch.cat([tgt_xy, tgt_z.unsqueeze(-1)], -1)  # [k, M, 3]

        obstacles = Obstacles.sample(
            cfg.world.obstacles,
            terrain,
            self.arena_size,
            k,
            gen,
            dev,
            keep_out=torch.cat([auv_pos, tgt_pos], 1),
            keep_out_radius=cfg.world.obstacles.clearance_m,
        )
        current = OceanCurrent.sample(cfg.world.currents, self.arena_size, k, gen, dev)
        # Face the centroid of the cluster's targets at launch.
        centroid = torch.zeros(k, self.n_clusters, 2, device=dev).index_add_(1, self.target_cluster, tgt_xy)
        centroid = centroid / torch.bincount(self.target_cluster, minlength=self.n_clusters).clamp(min=1).view(1, -1, 1)
        to_c = centroid[:, self.cluster] - auv_xy
        yaw = torch.atan2(to_c[..., 1], to_c[..., 0])
        zeros = torch.zeros(k, N, device=dev)
        auv = AUVState(
            pos=auv_pos,
            yaw=yaw,
            pitch=zeros.clone(),
            surge=zeros.clone(),
            yaw_rate=zeros.clone(),
            pitch_rate=zeros.clone(),
            vel_water=torch.zeros(k, N, 3, device=dev),
            vel_ground=torch.zeros(k, N, 3, device=dev),
        )
        targets = TargetState.sample(
            cfg.world.targets, tgt_pos, k, gen, dev, terrain, arena_size=self.arena_size, obstacles=obstacles
        )
        pid = AutopilotState.zeros(k, N, dev)
        # The USV's coarse long-range fix of every target, sent in Glo_Request (docs/environment.md: World).
        hint = tgt_pos + cfg.episode.coarse_position_std_m * torch.randn(k, M, 3, generator=gen, device=dev)
        hint[..., 2] = hint[..., 2].clamp(max=-1.0)

        def filled(value: float | int, *shape: int, dtype: torch.dtype = torch.float32) -> torch.Tensor:
            return torch.full((k, *shape), value, dtype=dtype, device=dev)

        fresh = EnvState(
            terrain=terrain,
            obstacles=obstacles,
            current=current,
            auv=auv,
            targets=targets,
            pid=pid,
            alive=filled(True, N, dtype=torch.bool),
            ego=ego_estimate(auv.pos, auv.vel_ground, auv.vel_water, cfg.perception.ego, gen),
            track=TrackState.empty(k, N, dev),
            hint=hint,
            # Every AUV on target 0, slot 0 of a group of one, until the allocation below decides.
            task_target=filled(0, N, dtype=torch.long),
            task_slot=filled(0, N, dtype=torch.long),
            task_group=filled(1, N, dtype=torch.long),
            task_phase=filled(0.0, M),
            assignment=filled(0, N, dtype=torch.long),
            ring_slot=filled(0, N, dtype=torch.long),
            ring_group=filled(1, N, dtype=torch.long),
            ring_phase=filled(0.0, N),
            prev_vel=filled(0.0, N, 3),
            last_action=filled(0.0, N, 3),
            last_reward=filled(0.0, N),
            last_flags=filled(0, N, dtype=torch.int32),
            step_count=filled(0, dtype=torch.long),
        )
        if first:
            self.worlds = fresh
        else:
            self.worlds.assign_(env_ids, fresh)

        # Tracks start from the USV's hint; they are not fresh until a sonar contact (search phase).
        mask = torch.zeros(self.num_envs, N, dtype=torch.bool, device=dev)
        mask[env_ids] = True
        self._allocate(env_ids, force=True)
        hint_per_agent = torch.gather(self.worlds.hint, 1, self.worlds.assignment.unsqueeze(-1).expand(-1, -1, 3))
        self.worlds.track = track_init(
            self.worlds.track, mask, hint_per_agent, cfg.episode.coarse_position_std_m, cfg.perception.tracker
        )
        self.worlds.track.age_s[mask] = cfg.perception.tracker.fresh_age_s
        self.metrics.reset(env_ids)
        self.network.reset(env_ids, self._network_input(briefing=True))

    # ------------------------------------------------------------------ allocation
    def _head_view(self, briefing: bool = False) -> HeadView | None:
        """What the heads know (`Network.head_view`); None under the ideal network and for
        `briefing`, the plan made before the dive, where every position is known."""
        return None if briefing else self.network.head_view()

    def _target_estimates(self, view: HeadView | None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """The cluster heads' fused estimate of every target, from what the heads know (`view`,
        from `_head_view`).

        Without a view (ideal network, or the briefing): the best member track, else the USV's
        hint. Acoustic network: the head's own track if it follows the target and is no older
        than the latest fix it received from its followers' detections, else that fix, else its
        own stale track, else the hint. Returns pos [B, M, 3], vel [B, M, 3], position variance
        trace [B, M] and age [B, M].
        """
        if view is None:
            return self._best_member_tracks()
        B, N, M = self.num_envs, self.n_agents, self.n_targets
        rows = (self._row_base[:, :1] + view.head_of_target.clamp(min=0)).view(-1)  # (world, head) in [B * N]
        pick = lambda t: t.reshape(B * N, -1).index_select(0, rows).view(B, M, -1).squeeze(-1)  # noqa: E731  [B, N, ...]
        m = torch.arange(M, device=self.device)
        own = (pick(self.worlds.assignment) == m) & pick(self.worlds.track.initialised) & (view.head_of_target >= 0)
        own_x = pick(self.worlds.track.x)
        own_pos, own_vel = own_x[..., :3], own_x[..., 3:]
        # The position variance trace per AUV, then the heads' (the same sums, row by row).
        own_var = pick(torch.diagonal(self.worlds.track.P[..., :3, :3], dim1=-2, dim2=-1).sum(-1))
        own_age = pick(self.worlds.track.age_s)
        has_fix = torch.isfinite(view.fix_age_s)
        use_own = own & (~has_fix | (own_age <= view.fix_age_s))
        use_fix = ~use_own & has_fix
        hint_var = torch.full((B, M), 3 * self.cfg.episode.coarse_position_std_m**2, device=self.device)
        hint_age = self.worlds.step_count.float().unsqueeze(-1).expand(B, M) * self.dt
        pos = torch.where(
            use_own.unsqueeze(-1), own_pos, torch.where(use_fix.unsqueeze(-1), view.fix_pos, self.worlds.hint)
        )
        vel = torch.where(use_own.unsqueeze(-1), own_vel, torch.zeros_like(own_vel))  # a fix has no velocity
        var = torch.where(use_own, own_var, torch.where(use_fix, 3 * view.fix_var, hint_var))
        age = torch.where(use_own, own_age, torch.where(use_fix, view.fix_age_s, hint_age))
        return pos, vel, var, age

    def _best_member_tracks(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Per target the live member track of least variance (mean over ties), else the hint."""
        B, N, M = self.num_envs, self.n_agents, self.n_targets
        var = self.worlds.track.P[..., 0, 0] + self.worlds.track.P[..., 1, 1] + self.worlds.track.P[..., 2, 2]  # [B, N]
        var = torch.where(self.worlds.alive & self.worlds.track.initialised, var, torch.full_like(var, float("inf")))
        best = torch.full((B, M), float("inf"), device=self.device)
        best.scatter_reduce_(1, self.worlds.assignment, var, reduce="amin")
        is_best = (var == torch.gather(best, 1, self.worlds.assignment)) & torch.isfinite(var)  # [B, N]
        weight = torch.zeros(B, M, device=self.device)
        x_sum = torch.zeros(B, M, 6, device=self.device)
        x_sum.scatter_add_(
            1, self.worlds.assignment.unsqueeze(-1).expand(B, N, 6), self.worlds.track.x * is_best.unsqueeze(-1)
        )
        weight.scatter_add_(1, self.worlds.assignment, is_best.float())
        have = weight > 0
        x = x_sum / weight.clamp(min=1).unsqueeze(-1)
        pos = torch.where(have.unsqueeze(-1), x[..., :3], self.worlds.hint)
        vel = torch.where(have.unsqueeze(-1), x[..., 3:], torch.zeros_like(self.worlds.hint))
        age = torch.full((B, M), float("inf"), device=self.device)
        age.scatter_reduce_(
            1,
            self.worlds.assignment,
            torch.where(is_best, self.worlds.track.age_s, torch.full_like(var, float("inf"))),
            reduce="amin",
        )
        hint_var = torch.full_like(best, 3 * self.cfg.episode.coarse_position_std_m**2)
        hint_age = self.worlds.step_count.float().unsqueeze(-1).expand(B, M) * self.dt
        return pos, vel, torch.where(have, best, hint_var), torch.where(have, age, hint_age)

    def _assignment_candidates(self, n: int, m: int) -> torch.Tensor | None:
        """All balanced assignments of a cluster of n AUVs to m targets (cached), or None if too many."""
        cache = self.__dict__.setdefault("_candidates", {})
        if (n, m) not in cache:
            cache[(n, m)] = balanced_assignments(n, m, self.device)
        return cache[(n, m)]

    def _allocate(self, env_ids: torch.Tensor, force: bool = False) -> None:
        """Balanced Hungarian assignment per cluster (docs/communication.md) for `env_ids`, with hysteresis.

        The heads plan from what they know (`Network.head_view`: the members' positions as last
        heard, the members they believe alive, their fused target estimates); `force` is the
        launch plan, made before the dive with every position known. The plan is the heads'
        Local_task (`task_*`); an AUV acts on it at once where the network says so
        (`learns_decision_now`: everyone under the ideal network, only the heads under the
        acoustic one), the others when a Loc_Request brings it.
        """
        if len(env_ids) == 0:
            return
        view = self._head_view(briefing=force)
        tgt_pos, _, tgt_var, _ = self._target_estimates(view)
        agent_pos = self.worlds.ego.pos if view is None else view.member_pos
        members_alive = self.worlds.alive if view is None else view.member_alive
        cost = torch.cdist(agent_pos[env_ids], tgt_pos[env_ids])  # [k, N, M]
        cost_np = cost.cpu().numpy()
        current_np = self.worlds.task_target[env_ids].cpu().numpy()
        alive_np = members_alive[env_ids].cpu().numpy()
        cluster_np = self.cluster.cpu().numpy()
        tcluster_np = self.target_cluster.cpu().numpy()
        new = current_np.copy()
        hysteresis = 0.0 if force else self.cfg.network.allocation.hysteresis
        for c in range(self.n_clusters):  # a loop over clusters and environments, never over agents
            members = np.flatnonzero(cluster_np == c)
            tgts = np.flatnonzero(tcluster_np == c)
            full = alive_np[:, members].all(1)  # worlds whose cluster is complete: one batched solve
            candidates = self._assignment_candidates(len(members), len(tgts))
            if candidates is not None and full.any():
                rows = np.flatnonzero(full)
                sub_cost = cost[rows][:, members][:, :, tgts]
                current = None
                if not force:
                    held = current_np[np.ix_(rows, members)]
                    local_held = np.searchsorted(tgts, held)
                    foreign = (local_held >= len(tgts)) | (tgts[np.minimum(local_held, len(tgts) - 1)] != held)
                    # -1: must re-plan that world. On the device of the costs: allocate_batched gathers them by it.
                    current = torch.as_tensor(np.where(foreign, -1, local_held), device=self.device)
                local, _ = allocate_batched(sub_cost, current, hysteresis, candidates)
                new[np.ix_(rows, members)] = tgts[local.cpu().numpy()]
                todo = np.flatnonzero(~full)
            else:
                todo = np.arange(len(env_ids))
            for e in todo:  # incomplete clusters (faults) or very large ones: Hungarian per world
                agents = members[alive_np[e, members]]
                c_tgts = tgts
                if len(agents) == 0:
                    continue
                if len(agents) < len(c_tgts):  # fewer live AUVs than targets: take the nearest targets
                    c_tgts = c_tgts[np.argsort(cost_np[e][np.ix_(agents, c_tgts)].min(0))[: len(agents)]]
                local_current = None if force else np.searchsorted(c_tgts, current_np[e, agents])
                if local_current is not None and (
                    (local_current >= len(c_tgts)).any()
                    or (c_tgts[np.minimum(local_current, len(c_tgts) - 1)] != current_np[e, agents]).any()
                ):
                    local_current = None  # current targets are not all in this set any more
                local, _ = allocate_cluster(cost_np[e][np.ix_(agents, c_tgts)], local_current, hysteresis)
                new[e, agents] = c_tgts[local]
        new_t = torch.as_tensor(new, device=self.device)
        self.worlds.task_target[env_ids] = new_t
        slot, group, phase = ring_slots(agent_pos[env_ids], tgt_pos[env_ids], new_t, members_alive[env_ids])
        self.worlds.task_slot[env_ids], self.worlds.task_group[env_ids], self.worlds.task_phase[env_ids] = (
            slot,
            group,
            phase,
        )
        adopt = torch.zeros(self.num_envs, self.n_agents, dtype=torch.bool, device=self.device)
        adopt[env_ids] = True if force else self.network.learns_decision_now(self.worlds.alive)[env_ids]
        # The estimates planned with: the assignment, the tracks and what the heads know are unchanged since.
        pos = torch.gather(tgt_pos, 1, self.worlds.task_target.unsqueeze(-1).expand(-1, -1, 3))
        std = torch.gather(tgt_var, 1, self.worlds.task_target).div(3).sqrt()
        phase = torch.gather(self.worlds.task_phase, 1, self.worlds.task_target)
        self._act_on(
            adopt,
            self.worlds.task_target,
            self.worlds.task_slot,
            self.worlds.task_group,
            phase,
            pos,
            std,
            restart=not force,
        )

    def _act_on(
        self,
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
        changed = mask & (target != self.worlds.assignment)
        self.worlds.assignment = torch.where(mask, target, self.worlds.assignment)
        self.worlds.ring_slot = torch.where(mask, slot, self.worlds.ring_slot)
        self.worlds.ring_group = torch.where(mask, group, self.worlds.ring_group)
        self.worlds.ring_phase = torch.where(mask, phase, self.worlds.ring_phase)
        if restart and bool(changed.any()):
            self.worlds.track = track_init(self.worlds.track, changed, est_pos, est_std, self.cfg.perception.tracker)
            self.worlds.track.age_s[changed] = self.cfg.perception.tracker.fresh_age_s

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue the B episodes in progress exactly (for training resume)."""
        if not self._initialised:
            raise RuntimeError("call reset() before state_dict()")
        out: dict[str, Any] = {"generator": self.generator.get_state(), "worlds": self.worlds.as_dict()}
        out["metrics"] = self.metrics.state.as_dict()
        out["network"] = self.network.state.as_dict() if self.network.state is not None else None
        if self.network.random_state() is not None:
            out["network_generator"] = self.network.random_state()
        return out

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if not self._initialised:
            self.reset()  # the layers' states are the templates the saved tensors are read into
        self.generator.set_state(state["generator"])
        if "network_generator" in state:
            self.network.set_random_state(state["network_generator"])
        # Copies, not views: the step updates some of these in place, and a state loaded twice
        # (rollouts from one saved state, samarl.diagnostics.action_gap) must give the same worlds.
        # (a checkpoint of an earlier version holds the worlds' fields at its top level)
        worlds = self.worlds.from_dict(state["worlds"]) if "worlds" in state else from_flat(self.worlds, state)
        self.worlds = worlds.to(self.device).clone()
        self.metrics.state = self.metrics.state.from_dict(state["metrics"]).to(self.device).clone()
        if state["network"] is not None:
            self.network.state = self.network.state.from_dict(state["network"]).to(self.device).clone()
        self._update_obstacle_view()
        self._initialised = True

    # ------------------------------------------------------------------ faults
    def fail_agents(self, env_ids: torch.Tensor | list[int], agent_ids: torch.Tensor | list[int]) -> None:
        """Switch AUVs off (a fault): they stop, stop sensing and transmitting, and leave the task."""
        env_ids = torch.as_tensor(env_ids, device=self.device, dtype=torch.long)
        agent_ids = torch.as_tensor(agent_ids, device=self.device, dtype=torch.long)
        failing = torch.zeros(len(env_ids), self.n_agents, dtype=torch.bool, device=self.device)
        failing[:, agent_ids] = True
        self._switch_off(env_ids, failing)

    def _switch_off(self, env_ids: torch.Tensor, failing: torch.Tensor) -> None:
        """AUVs `failing [k, N]` of the worlds `env_ids [k]` stop; their heads re-plan the task."""
        self.worlds.alive[env_ids] &= ~failing
        self._allocate(torch.unique(env_ids))

    def _scheduled_faults(self, env_ids: torch.Tensor) -> torch.Tensor:
        """[k, N] bool, the AUVs of worlds `env_ids` that the episode's faults switch off now: the
        fixed `failed_auvs`, the `failed_heads` LC-AUVs of lowest index, and `failed_followers`
        followers drawn at random (the draws only when some are asked for)."""
        ep, k, N = self.cfg.episode, len(env_ids), self.n_agents
        alive = self.worlds.alive[env_ids]
        failing = torch.zeros(k, N, dtype=torch.bool, device=self.device)
        failing[:, self._failed] = True
        heads = self.network.heads(self.worlds.alive)[env_ids] & alive
        if ep.failed_heads:
            # Rank the live heads by index (others past them); the first failed_heads of each world fail.
            index = torch.arange(N, device=self.device).expand(k, N)
            order = torch.where(heads, index, index + N).argsort(dim=1)[:, : ep.failed_heads]
            failing |= torch.zeros_like(failing).scatter_(1, order, torch.gather(heads, 1, order))
        if ep.failed_followers:
            followers = alive & ~heads & ~failing
            score = torch.rand((k, N), generator=self.generator, device=self.generator.device).to(self.device)
            chosen = (
                torch.where(followers, score, torch.full_like(score, -1.0)).topk(ep.failed_followers, dim=1).indices
            )
            failing |= torch.zeros_like(failing).scatter_(1, chosen, torch.gather(followers, 1, chosen))
        return failing

    # ------------------------------------------------------------------ step
    def step(self, actions: torch.Tensor) -> StepResult:
        if not self._initialised:
            raise RuntimeError("call reset() before step()")
        actions = as_actions(actions, self.num_envs, self.n_agents, self.device)
        cfg = self.cfg
        if self._faults_scheduled:
            due = torch.nonzero(self.worlds.step_count == cfg.episode.fail_at_step).squeeze(-1)
            if len(due):
                self._switch_off(due, self._scheduled_faults(due))
        actions = actions.clamp(-1.0, 1.0) * self.worlds.alive.unsqueeze(-1)
        approach_before = self._approach_distance()  # the approach shaping's Phi(s), with the assignment in force

        # Execution layer: setpoints -> PID -> thrust/torque -> dynamics with the current (docs/environment.md: Execution).
        current = self.worlds.current
        executed = self.execution.step(
            self.worlds.auv,
            self.worlds.pid,
            actions,
            current.velocity_field(),
            self.worlds.ego.current if self.cfg.execution.current_compensation else None,
            self.dt,
        )
        self.worlds.auv, self.worlds.pid, flags = executed.state, executed.pid, executed.flags
        # The obstacle distances and the seafloor under the AUVs serve the collision check and, where
        # no collision moved an AUV, the clearance and the obstacle observation of this step.
        sdf, floor = (
            self.worlds.obstacles.signed_distance(self.worlds.auv.pos),
            self.worlds.terrain.floor_z(self.worlds.auv.pos),
        )
        collisions = detect_collisions(
            self.worlds.auv.pos,
            cfg.world.auv.collision_radius_m,
            self.worlds.obstacles,
            self.worlds.terrain,
            self.arena_size,
            self.worlds.alive,
            obstacle_sdf=sdf,
            floor_z=floor,
        )
        self.worlds.auv = resolve_collisions(
            self.worlds.auv, collisions, self.worlds.obstacles, self.worlds.terrain, self.arena_size
        )
        moved = torch.nonzero(collisions.any.any(dim=-1)).squeeze(-1)
        if 2 * len(moved) > self.num_envs:
            # Most worlds: recompute them all, without the gathers and scatters (a world that did not
            # move gets the same values again).
            sdf, floor = (
                self.worlds.obstacles.signed_distance(self.worlds.auv.pos),
                self.worlds.terrain.floor_z(self.worlds.auv.pos),
            )
        elif len(moved):
            sdf[moved] = self.worlds.obstacles.select(moved).signed_distance(self.worlds.auv.pos[moved])
            floor[moved] = self.worlds.terrain.floor_z(self.worlds.auv.pos[moved], moved)
        self.worlds.current = self.worlds.current.step(self.dt, self.generator)
        self.worlds.targets = step_targets(
            self.worlds.targets,
            self.worlds.auv.pos,
            self.worlds.obstacles,
            self.worlds.terrain,
            self.arena_size,
            self.dt,
            cfg.world.targets,
            self.generator,
            auv_alive=self.worlds.alive,
        )
        self.worlds.step_count += 1
        self._update_obstacle_view(sdf, floor)

        # Perception and communication.
        self.worlds.ego = ego_estimate(
            self.worlds.auv.pos,
            self.worlds.auv.vel_ground,
            self.worlds.auv.vel_water,
            cfg.perception.ego,
            self.generator,
        )
        net = self._sense_and_communicate()
        # The heads re-plan on their period, and when a head changed or lost sight of a member.
        replan = (self.worlds.step_count % self._alloc_period_steps == 0) | net.replan
        if bool(replan.any()):
            self._allocate(torch.nonzero(replan).squeeze(-1))

        # Reward. The pairwise geometry runs batch-last ([N, N, B], see world.tensorops.batch_last).
        dist = self._dist_to_target()
        pos = batch_last(self.worlds.auv.pos)  # [3, N, B]
        live = batch_last(as_float(self.worlds.alive))  # [N, B]
        pair = pairwise_squared_distances(self.worlds.auv.pos).sqrt_()  # [N, N, B]
        live_pair = live[:, None] * live[None] * self._apart
        assignment = batch_last(self.worlds.assignment)
        same = torch.eq(assignment[:, None], assignment[None], out=torch.empty_like(pair)).mul_(live_pair)
        group = reverse_dims(same.sum(0) + 1.0)  # [B, N]
        tgt_vel = torch.gather(self.worlds.targets.vel, 1, self.worlds.assignment.unsqueeze(-1).expand(-1, -1, 3))
        reward = compute_reward(
            dist_m=dist,
            approach_before_m=approach_before,
            approach_m=self._approach_distance(dist),
            pair_dist=reverse_dims(pair),
            same_target=reverse_dims(same),
            teammates=reverse_dims(live_pair),
            group_size=group,
            vel=self.worlds.auv.vel_ground,
            prev_vel=self.worlds.prev_vel,
            target_vel=tgt_vel,
            collided=collisions.any,
            alive=self.worlds.alive,
            cfg=cfg.reward,
            v_max=self.v_max,
            a_max=cfg.world.auv.max_accel_m_s2,
            dt=self.dt,
        )
        self.worlds.prev_vel = self.worlds.auv.vel_ground.clone()
        self.worlds.last_action = actions
        self.worlds.last_reward = reward.total

        # Flags raised by the environment on top of the autopilot's saturation bits.
        clearance = self._clearance()
        flags = raise_flag(flags, ErrorFlag.TARGET_LOST, self.worlds.track.age_s > cfg.perception.tracker.fresh_age_s)
        flags = raise_flag(flags, ErrorFlag.COLLISION_RISK, clearance < cfg.execution.collision_risk_m)
        flags = raise_flag(flags, ErrorFlag.COLLIDED, collisions.any)
        flags = raise_flag(flags, ErrorFlag.FAULT, ~self.worlds.alive)
        self.worlds.last_flags = flags

        # Metrics.
        far = 1e30  # stands for "no live AUV" in the minima below
        tgt = batch_last(self.worlds.targets.pos)  # [3, M, B]
        tgt_d2 = sum(((pos[c, :, None] - tgt[c, None]) ** 2 for c in range(3)), (1.0 - live[:, None]) * far)
        nearest = tgt_d2.amin(0)  # [M, B] squared distance from each target to its nearest live AUV
        target_nearest = torch.where(nearest < 0.5 * far, nearest, math.inf).sqrt_().t()
        spacing = torch.add(pair, 1.0 - live_pair, alpha=far).amin(dim=(0, 1))
        spacing = torch.where(spacing < 0.5 * far, spacing, math.inf)
        comps = torch.stack([reward.components[c] for c in COMPONENTS], -1)
        self.metrics.update(
            self.worlds.step_count - 1,
            dist + torch.where(self.worlds.alive, 0.0, math.inf),
            target_nearest,
            spacing,
            collisions.any,
            reward.total,
            comps,
            net.bits_sent.sum(-1),
            net.delivered,
            net.expected,
            net.naive_bits,
        )

        truncated = self.worlds.step_count >= self.max_steps
        terminated = ~self.worlds.alive.any(-1)
        if cfg.episode.terminate_on_collision:
            terminated = terminated | collisions.any.any(-1)
        info: dict[str, Any] = {
            "collisions": {
                "auv": collisions.auv,
                "obstacle": collisions.obstacle,
                "seafloor": collisions.seafloor,
                "wall": collisions.wall,
                "any": collisions.any,
            },
            "error_flags": flags,
            "dist_to_target": dist,
            "assignment": self.worlds.assignment.clone(),
            "roles": net.roles,
            "alive": self.worlds.alive.clone(),
            "reward_components": reward.components,
            "scene_label_inputs": {"clearance_m": clearance, "estimate_age_s": self.worlds.track.age_s.clone()},
        }
        result = self._observe(
            reward.total,
            reward=reward,
            terminated=terminated,
            truncated=truncated,
            net=net,
            clearance=clearance,
            info=info,
        )
        done = terminated | truncated
        if done.any():
            ids = torch.nonzero(done).squeeze(-1)
            info["episode"] = {k: v for k, v in self.metrics.summarize(ids).items()}
            info["episode_env_ids"] = ids
            if self.autoreset:
                result.final_obs = result.obs.clone()
                result.final_state = result.state.clone()
                self._sample_worlds(ids, first=False)
                fresh = self._observe(torch.zeros_like(reward.total), first=True)
                result.obs[ids] = fresh.obs[ids]
                result.state[ids] = fresh.state[ids]
                result.topology[ids] = fresh.topology[ids]
                result.reception[ids] = fresh.reception[ids]
        return result

    # ------------------------------------------------------------------ perception + network
    def _network_input(self, briefing: bool = False, **measured: torch.Tensor) -> NetworkInput:
        """What the nodes transmit this step; without `measured` (det_info, det_info_vec,
        det_valid, det_rel_pos) nothing was detected (reset). `briefing`: the heads' estimates
        are the launch plan's (see `_target_estimates`)."""
        B, N = self.num_envs, self.n_agents
        est_pos, est_vel, est_var, est_age = self._target_estimates(self._head_view(briefing))
        shapes = {"det_info": (B, N, 3, 3), "det_info_vec": (B, N, 3), "det_valid": (B, N), "det_rel_pos": (B, N, 3)}
        nothing = {
            name: torch.zeros(shape, dtype=torch.bool if name == "det_valid" else None, device=self.device)
            for name, shape in shapes.items()
            if name not in measured
        }
        return NetworkInput(
            time_s=self.worlds.step_count.float() * self.dt,
            pos_est=self.worlds.ego.pos,
            vel_est=self.worlds.ego.vel_ground,
            true_pos=self.worlds.auv.pos,
            alive=self.worlds.alive,
            det_target=self.worlds.assignment,
            head_assignment=self.worlds.task_target,
            head_ring_slot=self.worlds.task_slot,
            head_ring_group=self.worlds.task_group,
            head_ring_phase=self.worlds.task_phase,
            head_est_pos=est_pos,
            head_est_vel=est_vel,
            head_est_std=est_var.clamp(min=0).div(3).sqrt(),
            head_est_age_s=est_age,
            instant_reward=self.worlds.last_reward,
            error_flags=self.worlds.last_flags,
            obstacles=self.worlds.obstacles,
            **{**nothing, **measured},
        )

    def _sense_and_communicate(self) -> NetworkOutput:
        """Sonar pings, the network exchange, and the Kalman update of every AUV's track.

        Each AUV pings its assigned target (the one its tracker follows and its `Loc_Reply`
        reports), so sonar, shadowing and fusion cost O(B*N), not O(B*N*M).
        """
        cfg, B, N = self.cfg, self.num_envs, self.n_agents
        assign = self.worlds.assignment
        tgt = torch.gather(self.worlds.targets.pos, 1, assign.unsqueeze(-1).expand(B, N, 3))  # [B, N, 3]
        blocked = self.worlds.obstacles.path_blocked(self.worlds.auv.pos, tgt)  # [B, N] sonar shadowing
        # The sonar functions take [B, N] observers x [B, M] targets; pair them as B*N worlds of 1 x 1.
        flat = (B * N, 1)
        observer, target = self.worlds.auv.pos.reshape(*flat, 3), tgt.view(*flat, 3)
        geometry = sonar_geometry(observer, target)
        alive, shadow = self.worlds.alive.view(*flat), blocked.view(*flat, 1)
        det = active_sonar(
            observer, target, cfg.perception.active, self.generator, alive=alive, blocked=shadow, geometry=geometry
        )
        detected = det.detected.view(B, N)
        # World-frame measurement: own position estimate + measured relative position.
        rel_pos = reshape_batch(det.rel_pos, B, N).contiguous()
        R = reshape_batch(det.rel_cov, B, N, k=2) + cfg.perception.ego.position_std_m**2 * self._eye3
        info, info_vec = information_form(self.worlds.ego.pos + rel_pos, R)
        inp = self._network_input(det_info=info, det_info_vec=info_vec, det_valid=detected, det_rel_pos=rel_pos)
        net = self.network.exchange(inp)
        # Act on the Local_task received; a new target restarts the track from the head's estimate.
        self._act_on(
            self.worlds.alive,
            net.assignment,
            net.ring_slot,
            net.ring_group,
            net.ring_phase,
            net.task_pos,
            net.task_std,
            restart=True,
        )
        own_valid = detected & (self.worlds.assignment == assign)  # own ping is about the task acted on
        own = own_valid.view(torch.uint8).to(info.dtype)
        valid = own_valid | net.target_info_valid
        z_comb, R_comb = from_information_form(
            torch.addcmul(net.target_info, info, own.view(B, N, 1, 1)),
            torch.addcmul(net.target_info_vec, info_vec, own.view(B, N, 1)),
            valid,
        )
        self.worlds.track = kf_predict(self.worlds.track, self.dt, cfg.perception.tracker)
        self.worlds.track = kf_update_position(self.worlds.track, z_comb, R_comb, valid)
        if cfg.perception.passive.enabled:
            pas = passive_sonar(
                observer, target, cfg.perception.passive, self.generator, alive=alive, blocked=shadow, geometry=geometry
            )
            pas_valid = pas.detected.view(B, N) & ~valid
            sigma = math.radians(cfg.perception.passive.sigma_bearing_deg)
            self.worlds.track = kf_update_bearing(
                self.worlds.track, self.worlds.ego.pos, pas.bearing.view(B, N), sigma, pas_valid
            )
        return net

    # ------------------------------------------------------------------ geometry helpers
    def _dist_to_target(self) -> torch.Tensor:
        tgt = torch.gather(self.worlds.targets.pos, 1, self.worlds.assignment.unsqueeze(-1).expand(-1, -1, 3))
        return (self.worlds.auv.pos - tgt).norm(dim=-1)  # [B, N]

    def _approach_distance(self, dist: torch.Tensor | None = None) -> torch.Tensor:
        """The distance the approach shaping's potential reads, [B, N]: |d - d_target| to the ring
        around the assigned target, or (`approach_to = "slot"`) to the AUV's ring slot point around
        the target's true position. `dist`: the distances to the targets, if known."""
        d_target = self.cfg.reward.d_target_m
        if self.cfg.reward.approach_to == "ring":
            return ((self._dist_to_target() if dist is None else dist) - d_target).abs()
        angle = self._slot_angle()
        tgt = torch.gather(self.worlds.targets.pos, 1, self.worlds.assignment.unsqueeze(-1).expand(-1, -1, 3))
        offset = torch.stack([torch.cos(angle), torch.sin(angle), torch.zeros_like(angle)], -1).mul_(d_target)
        return (self.worlds.auv.pos - tgt - offset).norm(dim=-1)

    def _wall_offsets(self, pos: torch.Tensor) -> torch.Tensor:
        """Signed distance to the nearer x and y walls (positive inside), [B, N, 2]: half - x for
        x >= 0, -(half + x) below."""
        xy = pos[..., :2]
        return (self.arena_size / 2.0 - xy.abs()).mul_(2.0 * ge(xy, 0.0) - 1.0)

    def _update_obstacle_view(self, sdf: torch.Tensor | None = None, floor: torch.Tensor | None = None) -> None:
        """Nearest obstacle of every AUV (distance [B, N], unit direction [B, N, 3]) and the seafloor
        z under it [B, N], once per step; `sdf`, `floor`: the AUVs' signed distances and seafloor, if known."""
        self._obstacle_near = self.worlds.obstacles.nearest(self.worlds.auv.pos, sdf)
        self._floor = self.worlds.terrain.floor_z(self.worlds.auv.pos) if floor is None else floor

    def _clearance(self) -> torch.Tensor:
        """Distance to the nearest obstacle, seafloor or wall, [B, N]."""
        obs_d, _ = self._obstacle_near
        x, y, z = channels_first(self.worlds.auv.pos, 1)
        altitude = z - self._floor
        half = self.arena_size / 2.0
        wall = torch.minimum((half - x.abs()).abs_(), (half - y.abs()).abs_())
        return torch.minimum(torch.minimum(obs_d, altitude), wall)

    def ring_points(self) -> torch.Tensor:
        """Each AUV's ring slot point around its target's estimate, [B, N, 3] (from Local_task)."""
        angle = self._slot_angle()
        est = self.worlds.track.x[..., :3]
        d = self.cfg.reward.d_target_m
        return est + d * torch.stack([torch.cos(angle), torch.sin(angle), torch.zeros_like(angle)], -1)

    def _slot_angle(self) -> torch.Tensor:
        return (
            self.worlds.ring_phase
            + 2 * math.pi * self.worlds.ring_slot.float() / self.worlds.ring_group.clamp(min=1).float()
        )

    # ------------------------------------------------------------------ observation
    def _observe(
        self,
        reward_total: torch.Tensor,
        *,
        first: bool = False,
        reward=None,
        terminated: torch.Tensor | None = None,
        truncated: torch.Tensor | None = None,
        net: NetworkOutput | None = None,
        clearance: torch.Tensor | None = None,
        info: dict[str, Any] | None = None,
    ) -> StepResult:
        cfg, B, N = self.cfg, self.num_envs, self.n_agents
        if first:
            self._update_obstacle_view()
        if net is None:
            net = self.network.exchange(self._network_input())
        if clearance is None:
            clearance = self._clearance()
        obs = self._observation(net)
        if not bool(self.worlds.alive.all()):  # a lost AUV observes zeros (times 1 would change nothing)
            obs.mul_(as_float(self.worlds.alive).unsqueeze(-1))
        state = self._global_state(net.topology)
        dist = self._dist_to_target()
        scene = label_scenes(
            clearance,
            self.worlds.track.age_s,
            dist,
            obstacle_range_m=cfg.episode.scene_obstacle_range_m,
            fresh_age_s=cfg.perception.tracker.fresh_age_s,
            d_target_m=cfg.reward.d_target_m,
        )
        zeros_b = torch.zeros(B, dtype=torch.bool, device=self.device)
        zeros = torch.zeros(B, N, device=self.device)
        info = {} if info is None else info
        info.setdefault("roles", net.roles)
        return StepResult(
            obs=obs,
            state=state,
            reward=reward_total,
            reward_scene=reward.scene if reward is not None else zeros,
            reward_general=reward.general if reward is not None else zeros.clone(),
            scene=scene,
            terminated=terminated if terminated is not None else zeros_b,
            truncated=truncated if truncated is not None else zeros_b.clone(),
            topology=net.topology,
            reception=net.reception,
            info=info,
        )

    def _observation(self, net: NetworkOutput) -> torch.Tensor:
        cfg = self.cfg
        auv, ego, track = self.worlds.auv, self.worlds.ego, self.worlds.track
        half = self.arena_size / 2.0
        depth_scale = cfg.world.arena.depth_max_m
        column = lambda t: t.unsqueeze(-1)  # noqa: E731  [B, N] -> [B, N, 1]
        ego_z = ego.pos[..., 2]
        P = channels_first(track.P, 2)
        pos_std = (P[0, 0] + P[1, 1] + P[2, 2]).clamp_(min=0).div_(3).sqrt_()
        rel_t = track.x[..., :3] - ego.pos
        slot_angle = self._slot_angle()
        cos_slot, sin_slot = slot_angle.cos(), slot_angle.sin()
        d = cfg.reward.d_target_m
        ring = rel_t / DIST_SCALE_M  # the ring slot point = estimate + d (cos, sin, 0)
        ring[..., 0].add_(cos_slot, alpha=d / DIST_SCALE_M)
        ring[..., 1].add_(sin_slot, alpha=d / DIST_SCALE_M)
        obs_d, obs_dir = self._obstacle_near  # the direction is zero where no obstacle is active
        parts = {
            "own_vel": ego.vel_ground / self.v_max,
            "own_heading": (column(auv.yaw.cos()), column(auv.yaw.sin())),
            "own_pitch": column(auv.pitch / math.radians(cfg.world.auv.max_pitch_deg)),
            "own_depth": column(ego_z / -depth_scale),
            "own_altitude": column(
                ((ego_z - self.worlds.terrain.floor_z(ego.pos)) / CLEARANCE_SCALE_M).clamp_(max=2.0)
            ),
            "own_position": (ego.pos[..., :2] / half, column(ego_z / depth_scale)),
            "target_rel_pos": rel_t / DIST_SCALE_M,
            "target_rel_vel": (track.x[..., 3:] - ego.vel_ground) / self.v_max,
            "target_age": column((track.age_s / AGE_SCALE_S).clamp_(max=10.0)),
            "target_std": column((pos_std / STD_SCALE_M).clamp_(max=10.0)),
            "ring_slot_rel": ring,
            "ring_slot_angle": (column(cos_slot), column(sin_slot)),
            "teammates": self._teammates(net),
            "obstacle": (obs_dir, column((obs_d / CLEARANCE_SCALE_M).clamp_(max=2.0))),
            "wall": (self._wall_offsets(ego.pos) / DIST_SCALE_M).clamp_(-2.0, 2.0),
            "current": ego.current / CURRENT_SCALE_M_S,
            "last_action": self.worlds.last_action,
        }
        return self.layout.build(parts)

    def _teammates(self, net: NetworkOutput) -> torch.Tensor:
        """The K nearest teammates by last received position (unknown ones last), each as
        rel. position / 100 m, rel. velocity / v_max, age / 10 s, known: [B, N, 8 K]."""
        B, N, K = self.num_envs, self.n_agents, self.layout.k_neighbors
        k = min(K, N - 1) if N > 1 else 0
        if k == 0:
            return torch.zeros(B, N, 8 * K, device=self.device)
        ego, unknown = self.worlds.ego, 1e30
        own_bl = batch_last(ego.pos)  # [3, N, B]
        if net.neighbor_pos.stride(1) == 0:  # every AUV's table the same rows (see `pick`)
            # The same sums batch-last, [N (j), N (i), B], from the [3, N, B] positions.
            dist2 = batch_last((1.0 - as_float(net.neighbor_known)).mul_(unknown))
            mate = batch_last(net.neighbor_pos[:, 0])  # [3, N, B]
            for c in range(3):
                gap = mate[c, :, None] - own_bl[c, None]
                dist2.addcmul_(gap, gap)
        else:
            own = [ego.pos[..., c].unsqueeze(-1) for c in range(3)]
            dist2 = (1.0 - as_float(net.neighbor_known)).mul_(unknown)  # [B, N, N] + squared distance below
            for c in range(3):
                gap = net.neighbor_pos[..., c] - own[c]
                dist2.addcmul_(gap, gap)
            dist2 = batch_last(dist2)
        near2, index = smallest_k(dist2, k)  # [k, N, B], teammate j along dim 0
        known = lt(near2, 0.5 * unknown)
        j = reverse_dims(index)  # [B, N, k]
        rows, shared_rows = None, None

        def pick(table: torch.Tensor) -> torch.Tensor:  # [B, N, N(, C)] -> [C, k, N, B]
            nonlocal rows, shared_rows
            if table.stride(1) == 0:
                # Every AUV's row is the same (the ideal network's tables are expanded views of a
                # [B, N, ...] one): pick from that one by (b, j), without materialising [B, N, N].
                if shared_rows is None:
                    shared_rows = (j + self._row_base[:, :1, None]).reshape(-1)  # (world, j) in [B * N]
                flat, at = table[:, 0].reshape(B * N, -1), shared_rows
            else:
                # Row (b, i, j) of the flattened [B * N * N] table is the b-th world's i-th AUV's entry on j.
                if rows is None:
                    rows = (j + self._row_base[:, :, None] * N).reshape(-1)  # [B * N * k]
                flat, at = table.reshape(B * N * N, -1), rows
            return batch_last(flat.index_select(0, at).view(B, N, k, -1))

        pos, vel, age = pick(net.neighbor_pos), pick(net.neighbor_vel), pick(net.neighbor_age_s)  # [C, k, N, B]
        own_pos, own_vel = own_bl[:, None], batch_last(ego.vel_ground)[:, None]  # [3, 1, N, B]
        features = torch.cat(
            [
                (pos - own_pos) * (known / DIST_SCALE_M),
                (vel - own_vel) * (known / self.v_max),
                age * (known / AGE_SCALE_S),
                known[None],
            ]
        )  # [8, k, N, B]
        mates = reverse_dims(features)  # [B, N, k, 8]
        if k < K:
            mates = torch.cat([mates, mates.new_zeros(B, N, K - k, 8)], dim=2)
        return mates.flatten(2)

    def _global_state(self, topology: torch.Tensor) -> torch.Tensor:
        """True state of every AUV, target and obstacle, the assignment and the topology, [B, S]."""
        cfg = self.cfg
        half = self.arena_size / 2.0
        depth = cfg.world.arena.depth_max_m
        scale = constant((half, half, depth), None, self.device)
        auv = self.worlds.auv
        onehot = torch.nn.functional.one_hot(self.worlds.assignment, self.n_targets).float()
        per_auv = torch.cat(
            [
                auv.pos / scale,
                auv.vel_ground / self.v_max,
                torch.stack([torch.cos(auv.yaw), torch.sin(auv.yaw), auv.pitch], -1),
                self.worlds.alive.float().unsqueeze(-1),
                onehot,
            ],
            -1,
        )  # [B, N, 10 + M]
        per_tgt = torch.cat([self.worlds.targets.pos / scale, self.worlds.targets.vel / self.v_max], -1)  # [B, M, 6]
        ob = self.worlds.obstacles
        per_obs = torch.cat(
            [
                ob.center / scale,
                (ob.radius / DIST_SCALE_M).unsqueeze(-1),
                ob.is_cylinder.float().unsqueeze(-1),
                ob.active.float().unsqueeze(-1),
            ],
            -1,
        ) * ob.active.float().unsqueeze(-1)  # [B, K, 6]
        time_frac = (self.worlds.step_count.float() / self.max_steps).unsqueeze(-1)
        parts = {
            "auvs": per_auv.flatten(1),
            "targets": per_tgt.flatten(1),
            "obstacles": per_obs.flatten(1),
            "topology": topology.float().flatten(1),
            "time": time_frac,
        }
        return torch.cat([parts[name] for name, _ in self._state_layout], -1)
