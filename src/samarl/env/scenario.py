"""The multi-AUV multi-target tracking task, as hooks over the batched ocean worlds.

`TrackingEnv` is the engine: the vehicles' execution layer and dynamics, collisions, currents,
the targets' motion, sonar, the acoustic network and the tracking filter, one batched step for
B worlds. What the AUVs are asked to do with them is the `TrackingScenario` here, the way VMAS's
`BaseScenario` and JaxMARL's environments split a task from its simulator:

    sample_worlds      where an episode starts (vehicles, targets, terrain, obstacles, currents)
    begin_episodes     the launch plan and the tracks it starts from
    allocate, act_on   the cluster heads' task allocation and the AUVs taking it up (env.tasking)
    reward             the four terms of the paper and safety, on the step's pairwise geometry
    record_metrics     tracking accuracy and the rest of the episode's statistics
    episode_ends       terminated and truncated
    observation        each AUV's local observation (its layout: env.observation)
    global_state       the true state the centralised critics read (its layout: env.state)
    scenes             the scene label of each AUV (env.scenes)

Every hook takes the engine (`env`) and reads its `worlds` (`EnvState`); a task that changes one
of them subclasses TrackingScenario and passes it as `TrackingEnv(..., scenario=...)`.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING

import torch

from samarl.comms.network import HeadView, NetworkOutput
from samarl.env.config import ScenarioConfig
from samarl.env.observation import (
    AGE_SCALE_S,
    CLEARANCE_SCALE_M,
    CURRENT_SCALE_M_S,
    DIST_SCALE_M,
    STD_SCALE_M,
    ObservationLayout,
)
from samarl.env.reward import COMPONENTS, Reward, compute_reward
from samarl.env.scenes import label_scenes
from samarl.env.state import EnvState, state_layout
from samarl.env.tasking import Allocator, Estimates, act_on, target_estimates
from samarl.execution.autopilot import AutopilotState
from samarl.perception.ego import ego_estimate
from samarl.perception.tracker import TrackState, track_init
from samarl.world.auv import AUVState
from samarl.world.collisions import CollisionInfo, pairwise_squared_distances
from samarl.world.currents import OceanCurrent
from samarl.world.obstacles import Obstacles
from samarl.world.targets import TargetState
from samarl.world.tensorops import (
    as_float,
    batch_last,
    channels_first,
    constant,
    ge,
    lt,
    reverse_dims,
    smallest_k,
)
from samarl.world.terrain import Terrain

if TYPE_CHECKING:
    from samarl.env.tracking_env import TrackingEnv


@dataclasses.dataclass
class Geometry:
    """The AUVs' pairwise geometry after a step, batch-last (`world.tensorops.batch_last`), which
    the reward and the metrics share."""

    dist: torch.Tensor  # [B, N] distance to the assigned target
    pos: torch.Tensor  # [3, N, B]
    live: torch.Tensor  # [N, B] 1.0 where alive
    pair: torch.Tensor  # [N, N, B] distances between AUVs
    live_pair: torch.Tensor  # [N, N, B] 1.0 for two distinct live AUVs


class TrackingScenario:
    """The tracking task of `cfg`: the hooks `TrackingEnv` calls (the module docstring lists them)."""

    def __init__(self, cfg: ScenarioConfig):
        self.cfg = cfg
        n, m = cfg.episode.n_auvs, cfg.episode.n_targets
        self.layout = ObservationLayout(cfg.perception.k_neighbors)
        self.state_layout = state_layout(n, m, cfg.world.obstacles.count_max)  # its segments, in order
        self._allocator = Allocator()

    @property
    def state_dim(self) -> int:
        return sum(size for _, size in self.state_layout)

    # ------------------------------------------------------------------ episodes
    def sample_worlds(self, env: TrackingEnv, k: int) -> EnvState:
        """k new worlds: terrain, obstacles, currents, the AUVs around their cluster's launch
        point facing its targets, the targets 100-300 m away, the USV's coarse fix of each."""
        cfg, gen, dev = self.cfg, env.generator, env.device
        N, M = env.n_agents, env.n_targets
        terrain = Terrain.sample(cfg.world.arena, k, gen, dev)
        launch_xy, auv_pos = self.launch_positions(env, k)
        tgt_pos = self.target_positions(env, launch_xy)
        obstacles = Obstacles.sample(
            cfg.world.obstacles,
            terrain,
            env.arena_size,
            k,
            gen,
            dev,
            keep_out=torch.cat([auv_pos, tgt_pos], 1),
            keep_out_radius=cfg.world.obstacles.clearance_m,
        )
        current = OceanCurrent.sample(cfg.world.currents, env.arena_size, k, gen, dev)
        auv = launch_state(env, auv_pos, tgt_pos)
        targets = TargetState.sample(
            cfg.world.targets, tgt_pos, k, gen, dev, terrain, arena_size=env.arena_size, obstacles=obstacles
        )
        # The USV's coarse long-range fix of every target, sent in Glo_Request (docs/environment.md: World).
        hint = tgt_pos + cfg.episode.coarse_position_std_m * torch.randn(k, M, 3, generator=gen, device=dev)
        hint[..., 2] = hint[..., 2].clamp(max=-1.0)

        def filled(value: float | int, *shape: int, dtype: torch.dtype = torch.float32) -> torch.Tensor:
            return torch.full((k, *shape), value, dtype=dtype, device=dev)

        return EnvState(
            terrain=terrain,
            obstacles=obstacles,
            current=current,
            auv=auv,
            targets=targets,
            pid=AutopilotState.zeros(k, N, dev),
            alive=filled(True, N, dtype=torch.bool),
            ego=ego_estimate(auv.pos, auv.vel_ground, auv.vel_water, cfg.perception.ego, gen),
            track=TrackState.empty(k, N, dev),
            hint=hint,
            # Every AUV on target 0, slot 0 of a group of one, until the allocation decides.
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

    def launch_positions(self, env: TrackingEnv, k: int) -> tuple[torch.Tensor, torch.Tensor]:
        """A launch point per cluster [k, C, 2] and the AUVs dispersed around it [k, N, 3]
        (docs/environment.md: World, initial placement)."""
        ep, gen, dev = self.cfg.episode, env.generator, env.device
        N, half = env.n_agents, env.arena_size / 2.0
        margin = min(0.6 * half, 100.0 + ep.launch_spread_m)
        launch_xy = (torch.rand(k, env.n_clusters, 2, generator=gen, device=dev) * 2 - 1) * (half - margin)
        radius = ep.launch_spread_m * torch.sqrt(torch.rand(k, N, generator=gen, device=dev))
        angle = 2 * math.pi * torch.rand(k, N, generator=gen, device=dev)
        auv_xy = launch_xy[:, env.cluster] + torch.stack([radius * torch.cos(angle), radius * torch.sin(angle)], -1)
        auv_z = -ep.launch_depth_m + 5.0 * (torch.rand(k, N, generator=gen, device=dev) * 2 - 1)
        return launch_xy, torch.cat([auv_xy, auv_z.unsqueeze(-1)], -1)

    def target_positions(self, env: TrackingEnv, launch_xy: torch.Tensor) -> torch.Tensor:
        """Targets 100-300 m (`target_distance_m`) from their cluster's launch point, inside the
        arena and the depth band, [k, M, 3]."""
        cfg, gen, dev = self.cfg, env.generator, env.device
        k, M, half = launch_xy.shape[0], env.n_targets, env.arena_size / 2.0
        lo, hi = cfg.episode.target_distance_m
        dist = lo + (hi - lo) * torch.rand(k, M, generator=gen, device=dev)
        bearing = 2 * math.pi * torch.rand(k, M, generator=gen, device=dev)
        tgt_xy = launch_xy[:, env.target_cluster] + torch.stack(
            [dist * torch.cos(bearing), dist * torch.sin(bearing)], -1
        )
        wall = cfg.world.targets.wall_margin_m
        tgt_xy = tgt_xy.clamp(-half + wall, half - wall)
        d_lo, d_hi = cfg.world.targets.depth_band_m
        tgt_z = -(d_lo + (d_hi - d_lo) * torch.rand(k, M, generator=gen, device=dev))
        return torch.cat([tgt_xy, tgt_z.unsqueeze(-1)], -1)

    def begin_episodes(self, env: TrackingEnv, env_ids: torch.Tensor) -> None:
        """The launch plan for the new worlds `env_ids`, and every track started from the USV's
        hint of its target: not fresh until a sonar contact (the search phase)."""
        cfg, worlds = self.cfg, env.worlds
        mask = torch.zeros(env.num_envs, env.n_agents, dtype=torch.bool, device=env.device)
        mask[env_ids] = True
        self.allocate(env, env_ids, force=True)
        hint_per_agent = torch.gather(worlds.hint, 1, worlds.assignment.unsqueeze(-1).expand(-1, -1, 3))
        worlds.track = track_init(
            worlds.track, mask, hint_per_agent, cfg.episode.coarse_position_std_m, cfg.perception.tracker
        )
        worlds.track.age_s[mask] = cfg.perception.tracker.fresh_age_s

    def allocate(self, env: TrackingEnv, env_ids: torch.Tensor, force: bool = False) -> None:
        """The cluster heads' balanced assignment with hysteresis for `env_ids` (`env.tasking.Allocator`);
        `force`: the launch plan, every position known."""
        self._allocator(env, env_ids, force)

    def act_on(self, env: TrackingEnv, mask: torch.Tensor, *task: torch.Tensor, restart: bool) -> None:
        """The AUVs of `mask` take up the Local_task `task` = (target, slot, group, phase, est_pos,
        est_std) they received (`env.tasking.act_on`)."""
        act_on(env, mask, *task, restart=restart)

    def target_estimates(self, env: TrackingEnv, view: HeadView | None) -> Estimates:
        """The heads' fused estimate of every target (`env.tasking.target_estimates`)."""
        return target_estimates(env, view)

    def episode_ends(self, env: TrackingEnv, collisions: CollisionInfo) -> tuple[torch.Tensor, torch.Tensor]:
        """(terminated, truncated) [B]: every AUV lost (or, with `terminate_on_collision`, any
        collision), and the step limit."""
        truncated = env.worlds.step_count >= env.max_steps
        terminated = ~env.worlds.alive.any(-1)
        if self.cfg.episode.terminate_on_collision:
            terminated = terminated | collisions.any.any(-1)
        return terminated, truncated

    # ------------------------------------------------------------------ reward and metrics
    def dist_to_target(self, env: TrackingEnv) -> torch.Tensor:
        """Each AUV's distance to its assigned target's true position, [B, N]."""
        tgt = torch.gather(env.worlds.targets.pos, 1, env.worlds.assignment.unsqueeze(-1).expand(-1, -1, 3))
        return (env.worlds.auv.pos - tgt).norm(dim=-1)

    def approach_distance(self, env: TrackingEnv, dist: torch.Tensor | None = None) -> torch.Tensor:
        """The distance the approach shaping's potential reads, [B, N]: |d - d_target| to the ring
        around the assigned target, or (`approach_to = "slot"`) to the AUV's ring slot point around
        the target's true position. `dist`: the distances to the targets, if known."""
        d_target = self.cfg.reward.d_target_m
        if self.cfg.reward.approach_to == "ring":
            return ((self.dist_to_target(env) if dist is None else dist) - d_target).abs()
        angle = self.slot_angle(env)
        tgt = torch.gather(env.worlds.targets.pos, 1, env.worlds.assignment.unsqueeze(-1).expand(-1, -1, 3))
        offset = torch.stack([torch.cos(angle), torch.sin(angle), torch.zeros_like(angle)], -1).mul_(d_target)
        return (env.worlds.auv.pos - tgt - offset).norm(dim=-1)

    def geometry(self, env: TrackingEnv) -> Geometry:
        """The step's pairwise geometry, batch-last ([N, N, B], see world.tensorops.batch_last)."""
        live = batch_last(as_float(env.worlds.alive))  # [N, B]
        return Geometry(
            dist=self.dist_to_target(env),
            pos=batch_last(env.worlds.auv.pos),
            live=live,
            pair=pairwise_squared_distances(env.worlds.auv.pos).sqrt_(),
            live_pair=live[:, None] * live[None] * env.apart,
        )

    def reward(
        self, env: TrackingEnv, geo: Geometry, approach_before: torch.Tensor, collisions: CollisionInfo
    ) -> Reward:
        """The reward of the step just taken: tracking, formation, smoothness, velocity
        consistency, safety and the approach shaping (`env.reward`). `approach_before`: the
        shaping's distance before the step (`approach_distance`)."""
        cfg, worlds = self.cfg, env.worlds
        assignment = batch_last(worlds.assignment)
        same = torch.eq(assignment[:, None], assignment[None], out=torch.empty_like(geo.pair)).mul_(geo.live_pair)
        group = reverse_dims(same.sum(0) + 1.0)  # [B, N]
        tgt_vel = torch.gather(worlds.targets.vel, 1, worlds.assignment.unsqueeze(-1).expand(-1, -1, 3))
        return compute_reward(
            dist_m=geo.dist,
            approach_before_m=approach_before,
            approach_m=self.approach_distance(env, geo.dist),
            pair_dist=reverse_dims(geo.pair),
            same_target=reverse_dims(same),
            teammates=reverse_dims(geo.live_pair),
            group_size=group,
            vel=worlds.auv.vel_ground,
            prev_vel=worlds.prev_vel,
            target_vel=tgt_vel,
            collided=collisions.any,
            alive=worlds.alive,
            cfg=cfg.reward,
            v_max=env.v_max,
            a_max=cfg.world.auv.max_accel_m_s2,
            dt=env.dt,
        )

    def record_metrics(
        self, env: TrackingEnv, geo: Geometry, reward: Reward, collisions: CollisionInfo, net: NetworkOutput
    ) -> None:
        """The step's distances, spacing, collisions, reward and traffic into `env.metrics`."""
        worlds, live, pair = env.worlds, geo.live, geo.pair
        far = 1e30  # stands for "no live AUV" in the minima below
        tgt = batch_last(worlds.targets.pos)  # [3, M, B]
        tgt_d2 = sum(((geo.pos[c, :, None] - tgt[c, None]) ** 2 for c in range(3)), (1.0 - live[:, None]) * far)
        nearest = tgt_d2.amin(0)  # [M, B] squared distance from each target to its nearest live AUV
        target_nearest = torch.where(nearest < 0.5 * far, nearest, math.inf).sqrt_().t()
        spacing = torch.add(pair, 1.0 - geo.live_pair, alpha=far).amin(dim=(0, 1))
        spacing = torch.where(spacing < 0.5 * far, spacing, math.inf)
        comps = torch.stack([reward.components[c] for c in COMPONENTS], -1)
        env.metrics.update(
            worlds.step_count - 1,
            geo.dist + torch.where(worlds.alive, 0.0, math.inf),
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

    # ------------------------------------------------------------------ scenes
    def scenes(self, env: TrackingEnv, clearance: torch.Tensor, dist: torch.Tensor | None = None) -> torch.Tensor:
        """Each AUV's scene label, [B, N] long (samarl.env.scenes); `dist`: the distances to the
        targets, if known."""
        cfg = self.cfg
        return label_scenes(
            clearance,
            env.worlds.track.age_s,
            self.dist_to_target(env) if dist is None else dist,
            obstacle_range_m=cfg.episode.scene_obstacle_range_m,
            fresh_age_s=cfg.perception.tracker.fresh_age_s,
            d_target_m=cfg.reward.d_target_m,
        )

    # ------------------------------------------------------------------ the ring
    def slot_angle(self, env: TrackingEnv) -> torch.Tensor:
        """Each AUV's ring slot angle around its target, [B, N] (from Local_task)."""
        worlds = env.worlds
        return worlds.ring_phase + 2 * math.pi * worlds.ring_slot.float() / worlds.ring_group.clamp(min=1).float()

    def ring_points(self, env: TrackingEnv) -> torch.Tensor:
        """Each AUV's ring slot point around its target's estimate, [B, N, 3] (from Local_task)."""
        angle = self.slot_angle(env)
        est = env.worlds.track.x[..., :3]
        d = self.cfg.reward.d_target_m
        return est + d * torch.stack([torch.cos(angle), torch.sin(angle), torch.zeros_like(angle)], -1)

    # ------------------------------------------------------------------ observation
    def observation(self, env: TrackingEnv, net: NetworkOutput) -> torch.Tensor:
        """Every AUV's local observation, [B, N, O] (the layout: `ObservationLayout`)."""
        cfg = self.cfg
        auv, ego, track = env.worlds.auv, env.worlds.ego, env.worlds.track
        half = env.arena_size / 2.0
        depth_scale = cfg.world.arena.depth_max_m
        column = lambda t: t.unsqueeze(-1)  # noqa: E731  [B, N] -> [B, N, 1]
        ego_z = ego.pos[..., 2]
        P = channels_first(track.P, 2)
        pos_std = (P[0, 0] + P[1, 1] + P[2, 2]).clamp_(min=0).div_(3).sqrt_()
        rel_t = track.x[..., :3] - ego.pos
        slot_angle = self.slot_angle(env)
        cos_slot, sin_slot = slot_angle.cos(), slot_angle.sin()
        d = cfg.reward.d_target_m
        ring = rel_t / DIST_SCALE_M  # the ring slot point = estimate + d (cos, sin, 0)
        ring[..., 0].add_(cos_slot, alpha=d / DIST_SCALE_M)
        ring[..., 1].add_(sin_slot, alpha=d / DIST_SCALE_M)
        obs_d, obs_dir = env.obstacle_near  # the direction is zero where no obstacle is active
        parts = {
            "own_vel": ego.vel_ground / env.v_max,
            "own_heading": (column(auv.yaw.cos()), column(auv.yaw.sin())),
            "own_pitch": column(auv.pitch / math.radians(cfg.world.auv.max_pitch_deg)),
            "own_depth": column(ego_z / -depth_scale),
            "own_altitude": column(((ego_z - env.worlds.terrain.floor_z(ego.pos)) / CLEARANCE_SCALE_M).clamp_(max=2.0)),
            "own_position": (ego.pos[..., :2] / half, column(ego_z / depth_scale)),
            "target_rel_pos": rel_t / DIST_SCALE_M,
            "target_rel_vel": (track.x[..., 3:] - ego.vel_ground) / env.v_max,
            "target_age": column((track.age_s / AGE_SCALE_S).clamp_(max=10.0)),
            "target_std": column((pos_std / STD_SCALE_M).clamp_(max=10.0)),
            "ring_slot_rel": ring,
            "ring_slot_angle": (column(cos_slot), column(sin_slot)),
            "teammates": self.teammates(env, net),
            "obstacle": (obs_dir, column((obs_d / CLEARANCE_SCALE_M).clamp_(max=2.0))),
            "wall": (wall_offsets(ego.pos, env.arena_size) / DIST_SCALE_M).clamp_(-2.0, 2.0),
            "current": ego.current / CURRENT_SCALE_M_S,
            "last_action": env.worlds.last_action,
        }
        return self.layout.build(parts)

    def teammates(self, env: TrackingEnv, net: NetworkOutput) -> torch.Tensor:
        """The K nearest teammates by last received position (unknown ones last), each as
        rel. position / 100 m, rel. velocity / v_max, age / 10 s, known: [B, N, 8 K]."""
        B, N, K = env.num_envs, env.n_agents, self.layout.k_neighbors
        k = min(K, N - 1) if N > 1 else 0
        if k == 0:
            return torch.zeros(B, N, 8 * K, device=env.device)
        ego, unknown = env.worlds.ego, 1e30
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
                    shared_rows = (j + env.row_base[:, :1, None]).reshape(-1)  # (world, j) in [B * N]
                flat, at = table[:, 0].reshape(B * N, -1), shared_rows
            else:
                # Row (b, i, j) of the flattened [B * N * N] table is the b-th world's i-th AUV's entry on j.
                if rows is None:
                    rows = (j + env.row_base[:, :, None] * N).reshape(-1)  # [B * N * k]
                flat, at = table.reshape(B * N * N, -1), rows
            return batch_last(flat.index_select(0, at).view(B, N, k, -1))

        pos, vel, age = pick(net.neighbor_pos), pick(net.neighbor_vel), pick(net.neighbor_age_s)  # [C, k, N, B]
        own_pos, own_vel = own_bl[:, None], batch_last(ego.vel_ground)[:, None]  # [3, 1, N, B]
        features = torch.cat(
            [
                (pos - own_pos) * (known / DIST_SCALE_M),
                (vel - own_vel) * (known / env.v_max),
                age * (known / AGE_SCALE_S),
                known[None],
            ]
        )  # [8, k, N, B]
        mates = reverse_dims(features)  # [B, N, k, 8]
        if k < K:
            mates = torch.cat([mates, mates.new_zeros(B, N, K - k, 8)], dim=2)
        return mates.flatten(2)

    def global_state(self, env: TrackingEnv, topology: torch.Tensor) -> torch.Tensor:
        """True state of every AUV, target and obstacle, the assignment and the topology, [B, S]
        (the segments: `state_layout`)."""
        half = env.arena_size / 2.0
        scale = constant((half, half, self.cfg.world.arena.depth_max_m), None, env.device)
        worlds, auv = env.worlds, env.worlds.auv
        onehot = torch.nn.functional.one_hot(worlds.assignment, env.n_targets).float()
        per_auv = torch.cat(
            [
                auv.pos / scale,
                auv.vel_ground / env.v_max,
                torch.stack([torch.cos(auv.yaw), torch.sin(auv.yaw), auv.pitch], -1),
                worlds.alive.float().unsqueeze(-1),
                onehot,
            ],
            -1,
        )  # [B, N, 10 + M]
        per_tgt = torch.cat([worlds.targets.pos / scale, worlds.targets.vel / env.v_max], -1)  # [B, M, 6]
        ob = worlds.obstacles
        per_obs = torch.cat(
            [
                ob.center / scale,
                (ob.radius / DIST_SCALE_M).unsqueeze(-1),
                ob.is_cylinder.float().unsqueeze(-1),
                ob.active.float().unsqueeze(-1),
            ],
            -1,
        ) * ob.active.float().unsqueeze(-1)  # [B, K, 6]
        time_frac = (worlds.step_count.float() / env.max_steps).unsqueeze(-1)
        parts = {
            "auvs": per_auv.flatten(1),
            "targets": per_tgt.flatten(1),
            "obstacles": per_obs.flatten(1),
            "topology": topology.float().flatten(1),
            "time": time_frac,
        }
        return torch.cat([parts[name] for name, _ in self.state_layout], -1)


def launch_state(env: TrackingEnv, auv_pos: torch.Tensor, tgt_pos: torch.Tensor) -> AUVState:
    """The AUVs at rest at `auv_pos` [k, N, 3], each facing the centroid of its cluster's targets."""
    k, N, dev = auv_pos.shape[0], env.n_agents, env.device
    auv_xy, tgt_xy = auv_pos[..., :2], tgt_pos[..., :2]
    centroid = torch.zeros(k, env.n_clusters, 2, device=dev).index_add_(1, env.target_cluster, tgt_xy)
    centroid = centroid / torch.bincount(env.target_cluster, minlength=env.n_clusters).clamp(min=1).view(1, -1, 1)
    to_c = centroid[:, env.cluster] - auv_xy
    zeros = torch.zeros(k, N, device=dev)
    return AUVState(
        pos=auv_pos,
        yaw=torch.atan2(to_c[..., 1], to_c[..., 0]),
        pitch=zeros.clone(),
        surge=zeros.clone(),
        yaw_rate=zeros.clone(),
        pitch_rate=zeros.clone(),
        vel_water=torch.zeros(k, N, 3, device=dev),
        vel_ground=torch.zeros(k, N, 3, device=dev),
    )


def wall_offsets(pos: torch.Tensor, arena_size: float) -> torch.Tensor:
    """Signed distance to the nearer x and y walls (positive inside), [B, N, 2]: half - x for
    x >= 0, -(half + x) below."""
    xy = pos[..., :2]
    return (arena_size / 2.0 - xy.abs()).mul_(2.0 * ge(xy, 0.0) - 1.0)
