"""Target motion: random turns, evasion from close AUVs, waypoint loops; walls and obstacles avoided.

Every target runs all three models each step and keeps the one its `motion` code selects, so the
step costs the same tensor operations for any mix of models and any number of targets.

A target is a unicycle in the horizontal plane: heading ψ turns towards a desired heading at no
more than `max_turn_rate_deg_s`, at a constant speed; depth is steered towards a goal depth by a
proportional climb rate. The desired heading is the model's goal direction plus potential-field
terms (Khatib 1986) that push away from walls within `wall_margin_m` and around obstacles within
`obstacle_margin_m` (repulsion plus a tangential term, so a target slides round an obstacle
instead of stalling in front of it).
"""

from __future__ import annotations

import dataclasses
import math

import torch

from samarl.tensorstate import TensorState
from samarl.world.config import TargetConfig
from samarl.world.obstacles import Obstacles
from samarl.world.sampling import randint, uniform, uniform_angle
from samarl.world.tensorops import as_float, batch_last, channels_first, constant, ge, gt, le, lt, select, wrap_angle
from samarl.world.terrain import Terrain

MOTION_MODELS = ("random_turn", "evasive", "waypoint")
"""Index of each model in `TargetState.motion`."""
RANDOM_TURN, EVASIVE, WAYPOINT = range(3)

MAX_RANDOM_TURN_RAD = math.radians(120.0)  # a random turn changes the heading goal by up to this
WAYPOINT_REACHED_M = 15.0  # horizontal distance at which a waypoint counts as visited
DEPTH_GAIN_PER_S = 0.05  # climb rate per metre of depth error [1/s]
MAX_CLIMB_ANGLE_RAD = math.radians(20.0)  # steepest path angle of a target
AVOID_GAIN = 3.0  # weight of a wall or obstacle at contact, relative to the goal direction (1)
FLOOR_CLEARANCE_M = 5.0  # the depth goal stays this far above the seafloor
SURFACE_CLEARANCE_M = 2.0  # ... and this far below the surface
_WAYPOINT_CANDIDATES = 16


@dataclasses.dataclass
class TargetState(TensorState):
    pos: torch.Tensor  # [B, M, 3] [m]
    vel: torch.Tensor  # [B, M, 3] [m/s]
    heading: torch.Tensor  # [B, M] ψ [rad]
    base_speed: torch.Tensor  # [B, M] cruising speed [m/s]
    motion: torch.Tensor  # [B, M] long, index into MOTION_MODELS
    heading_goal: torch.Tensor  # [B, M] random-turn heading goal [rad]
    depth_goal: torch.Tensor  # [B, M] depth goal of random_turn / evasive [m]
    turn_timer: torch.Tensor  # [B, M] seconds to the next random turn
    evade_timer: torch.Tensor  # [B, M] seconds of evasion left (> 0 while evading)
    cooldown_timer: torch.Tensor  # [B, M] seconds before evasion may trigger again
    waypoints: torch.Tensor  # [B, M, W, 3] the loop of waypoints [m]
    waypoint_index: torch.Tensor  # [B, M] long, the waypoint being approached

    @property
    def evading(self) -> torch.Tensor:
        """[B, M] bool, the target is fleeing an AUV."""
        return self.evade_timer > 0

    @classmethod
    def sample(
        cls,
        cfg: TargetConfig,
        start_pos: torch.Tensor,
        num_envs: int,
        generator: torch.Generator,
        device: torch.device | str,
        terrain: Terrain,
        arena_size: float | None = None,
        obstacles: Obstacles | None = None,
    ) -> "TargetState":
        """Targets at `start_pos: [B, M, 3]` with seeded speeds, headings, models and waypoint loops.

        Waypoints lie in the depth band, inside the walls' margin (`arena_size`, default the
        terrain's), and clear of `obstacles` by `obstacle_margin_m` where a candidate allows it.
        """
        b, m = num_envs, start_pos.shape[1]
        w = cfg.waypoint_count
        if cfg.motion == "mixed":
            motion = randint((b, m), 0, len(MOTION_MODELS) - 1, generator, device)
        else:
            motion = torch.full((b, m), MOTION_MODELS.index(cfg.motion), dtype=torch.long, device=device)
        heading = uniform_angle((b, m), generator, device)
        base_speed = uniform((b, m), cfg.speed_min_m_s, cfg.speed_max_m_s, generator, device)
        lo, hi = cfg.depth_band_m

        half = (terrain.size_m if arena_size is None else arena_size) / 2.0
        inset = min(cfg.wall_margin_m + WAYPOINT_REACHED_M, 0.9 * half)
        c = _WAYPOINT_CANDIDATES
        wp_xy = uniform((b, m * w * c, 2), -(half - inset), half - inset, generator, device)
        wp_depth = uniform((b, m * w * c), lo, hi, generator, device)
        wp = torch.cat([wp_xy, -wp_depth[..., None]], dim=-1)  # [B, M*W*C, 3]
        if obstacles is not None and obstacles.radius.shape[1]:
            clear = obstacles.signed_distance(wp).amin(dim=-1) >= cfg.obstacle_margin_m  # [B, M*W*C]
        else:
            clear = torch.ones(wp.shape[:2], dtype=torch.bool, device=device)
        first = clear.reshape(b, m, w, c).to(torch.int8).argmax(dim=-1)  # [B, M, W] first clear candidate
        wp = wp.reshape(b, m, w, c, 3)
        waypoints = torch.gather(wp, 3, first[..., None, None].expand(b, m, w, 1, 3)).squeeze(3)

        return cls(
            pos=start_pos.clone(),
            vel=base_speed[..., None] * torch.stack([heading.cos(), heading.sin(), torch.zeros_like(heading)], -1),
            heading=heading,
            base_speed=base_speed,
            motion=motion,
            heading_goal=heading.clone(),
            depth_goal=_clamp_depth_goal(uniform((b, m), lo, hi, generator, device), start_pos, terrain),
            turn_timer=uniform((b, m), cfg.turn_interval_min_s, cfg.turn_interval_max_s, generator, device),
            evade_timer=torch.zeros(b, m, device=device),
            cooldown_timer=torch.zeros(b, m, device=device),
            waypoints=waypoints,
            waypoint_index=torch.zeros(b, m, dtype=torch.long, device=device),
        )


def step_targets(
    state: TargetState,
    auv_pos: torch.Tensor,
    obstacles: Obstacles,
    terrain: Terrain,
    arena_size: float,
    dt: float,
    cfg: TargetConfig,
    generator: torch.Generator,
    auv_alive: torch.Tensor | None = None,
) -> TargetState:
    """Advance the targets by `dt`; `auv_pos: [B, N, 3]` (only `auv_alive: [B, N]` ones scare evasive targets).

    Written per component on [B, M] (and [B, M, N], [B, M, K]) tensors, with 0/1 float masks.
    """
    pos = channels_first(state.pos, 1)  # [3, B, M]
    heading_goal, depth_goal, turn_timer = _random_turn_goals(state, dt, cfg, generator)
    flee_heading, evade_timer, cooldown, evading = _evasion(state, auv_pos, auv_alive, dt, cfg)
    waypoint_index, wp = _waypoint_goal(state, pos)
    to_x, to_y = wp[0] - pos[0], wp[1] - pos[1]

    is_wp = as_float(state.motion == WAYPOINT, state.pos.dtype)
    goal_heading = select(is_wp, torch.atan2(to_y, to_x), select(evading, flee_heading, heading_goal))
    goal_depth = select(is_wp, -wp[2], depth_goal)
    speed = select(
        evading, (state.base_speed * cfg.evasive_speed_gain).clamp(max=cfg.evasive_speed_max_m_s), state.base_speed
    )
    steer, climb, avoiding = _steer_clear(state, pos, goal_heading, obstacles, arena_size, cfg)
    # A random-turn goal that points into a wall or obstacle is replaced by the way out, and an
    # evading target keeps its escape heading once the evasion ends.
    heading_goal = select(torch.maximum(gt(avoiding, 0.0), evading) * (1.0 - is_wp), steer, heading_goal)

    max_turn = math.radians(cfg.max_turn_rate_deg_s) * dt
    heading = wrap_angle(state.heading + wrap_angle(steer - state.heading).clamp_(-max_turn, max_turn))

    # Depth: proportional climb towards the goal (raised over obstacles), path angle limited.
    z_goal = -_clamp_depth_goal(goal_depth - climb, state.pos, terrain)
    vz_max = speed * math.sin(MAX_CLIMB_ANGLE_RAD)
    vz = torch.maximum(torch.minimum(DEPTH_GAIN_PER_S * (z_goal - pos[2]), vz_max), -vz_max)
    v_h = torch.sqrt((speed * speed - vz * vz).clamp_min(0.0))
    vel = torch.stack([v_h * heading.cos(), v_h * heading.sin(), vz], dim=-1)
    return dataclasses.replace(
        state,
        pos=torch.add(state.pos, vel, alpha=dt),
        vel=vel,
        heading=heading,
        heading_goal=heading_goal,
        depth_goal=depth_goal,
        turn_timer=turn_timer,
        evade_timer=evade_timer,
        cooldown_timer=cooldown,
        waypoint_index=waypoint_index,
    )


def _random_turn_goals(
    state: TargetState, dt: float, cfg: TargetConfig, generator: torch.Generator
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """random_turn: at random intervals, a new heading goal and depth goal; (heading goal, depth
    goal, turn timer), [B, M] each."""
    b, m = state.heading.shape
    dev = state.pos.device
    lo, hi = cfg.depth_band_m
    turn_timer = state.turn_timer - dt
    due = le(turn_timer, 0.0)
    turn = uniform((b, m), -MAX_RANDOM_TURN_RAD, MAX_RANDOM_TURN_RAD, generator, dev)
    new_depth = uniform((b, m), lo, hi, generator, dev)
    new_interval = uniform((b, m), cfg.turn_interval_min_s, cfg.turn_interval_max_s, generator, dev)
    heading_goal = select(due, wrap_angle(state.heading + turn), state.heading_goal)
    depth_goal = select(due, new_depth, state.depth_goal)
    return heading_goal, depth_goal, select(due, new_interval, turn_timer)


def _evasion(
    state: TargetState, auv_pos: torch.Tensor, auv_alive: torch.Tensor | None, dt: float, cfg: TargetConfig
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """evasive: flee the nearest live AUV inside the trigger range for a while, then cool down;
    (flee heading, evasion timer, cooldown timer, evading as 0/1), [B, M] each.

    The target-AUV pairs run batch-last, [N, M, B] (see world.tensorops.batch_last).
    """
    dev, dtype = state.pos.device, state.pos.dtype
    auv, tgt = batch_last(auv_pos), batch_last(state.pos)  # [3, N, B], [3, M, B]
    away_x = tgt[0][None] - auv[0][:, None]  # [N, M, B] from AUV to target
    away_y = tgt[1][None] - auv[1][:, None]
    away_z = tgt[2][None] - auv[2][:, None]
    dist2 = torch.addcmul(torch.addcmul(away_x * away_x, away_y, away_y), away_z, away_z)
    if auv_alive is not None:
        dist2 = dist2 + batch_last(torch.where(auv_alive, 0.0, math.inf).to(dtype))[:, None]
    nearest_dist2 = dist2.amin(dim=0)  # [M, B]
    # The first AUV at that distance (all of them when every AUV is dead, which gives AUV 0).
    auv_index = torch.arange(dist2.shape[0], dtype=dtype, device=dev)[:, None, None]
    nearest = torch.add(auv_index, gt(dist2, nearest_dist2), alpha=dist2.shape[0]).amin(dim=0).long()[None]
    flee_heading = torch.atan2(torch.gather(away_y, 0, nearest)[0], torch.gather(away_x, 0, nearest)[0]).t()
    nearest_dist2 = nearest_dist2.t()  # [B, M]
    was_evading = gt(state.evade_timer, 0.0)
    evade_timer = (state.evade_timer - dt).clamp_min(0.0)
    ended = was_evading * le(evade_timer, 0.0)
    cooldown = select(
        ended, torch.full_like(evade_timer, cfg.evasive_cooldown_s), (state.cooldown_timer - dt).clamp_min(0.0)
    )
    is_evasive = as_float(state.motion == EVASIVE, dtype)
    trigger = is_evasive * le(evade_timer, 0.0) * le(cooldown, 0.0) * lt(nearest_dist2, cfg.evasive_trigger_m**2)
    evade_timer = select(trigger, torch.full_like(evade_timer, cfg.evasive_duration_s), evade_timer)
    return flee_heading, evade_timer, cooldown, gt(evade_timer, 0.0)


def _waypoint_goal(state: TargetState, pos: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """waypoint: head for the current waypoint, moving on when it is reached; (waypoint index
    [B, M], the waypoint [3, B, M]) for `pos: [3, B, M]`."""
    b, m = state.heading.shape

    def current_waypoint(index: torch.Tensor) -> torch.Tensor:
        return channels_first(torch.gather(state.waypoints, 2, index[..., None, None].expand(b, m, 1, 3)).squeeze(2), 1)

    wp = current_waypoint(state.waypoint_index)
    to_x, to_y = wp[0] - pos[0], wp[1] - pos[1]
    reached = torch.addcmul(to_x * to_x, to_y, to_y) < WAYPOINT_REACHED_M**2
    waypoint_index = (state.waypoint_index + reached) % state.waypoints.shape[2]
    return waypoint_index, current_waypoint(waypoint_index)


def _steer_clear(
    state: TargetState,
    pos: torch.Tensor,
    goal_heading: torch.Tensor,
    obstacles: Obstacles,
    arena_size: float,
    cfg: TargetConfig,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Potential field: goal direction + wall repulsion + obstacle repulsion and circulation; (the
    steering heading, the depth goal's rise over obstacles, the strongest ramp > 0 inside a
    margin), [B, M] each, for `pos: [3, B, M]`."""
    dev, dtype = state.pos.device, state.pos.dtype
    forward_x, forward_y = state.heading.cos(), state.heading.sin()
    desired_x, desired_y = goal_heading.cos(), goal_heading.sin()
    half = arena_size / 2.0
    # Four walls with inward normals +e_x, +e_y, -e_x, -e_y, and their ramps [4, B, M].
    wall_n = constant(((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0)), dtype, dev)[..., None, None]
    wall_w = _ramp(half + torch.stack((pos[0], pos[1], -pos[0], -pos[1])), cfg.wall_margin_m)
    push_x, push_y = _avoid(desired_x, desired_y, wall_n[:, 0], wall_n[:, 1], wall_w, dim=0)
    desired_x, desired_y = desired_x + push_x, desired_y + push_y
    avoiding = wall_w.amax(dim=0)  # > 0 inside a margin
    climb = torch.zeros_like(state.heading)
    if obstacles.radius.shape[1]:
        # Batch-last, [K, M, B]: the obstacle terms of every target, summed over the obstacles (dim 0).
        sdf, normal = obstacles.distance_and_normal(state.pos)  # [B, M, K], [B, M, K, 3]
        normal_x, normal_y, normal_z = batch_last(normal)  # [K, M, B] each
        forward_x, forward_y = batch_last(forward_x), batch_last(forward_y)  # [M, B]
        share = torch.hypot(normal_x, normal_y)  # horizontal share of the normal
        inv_share = 1.0 / share.clamp_min(1e-6)
        n_x, n_y = normal_x * inv_share, normal_y * inv_share
        weight = _ramp(batch_last(sdf), cfg.obstacle_margin_m)
        tangent_x, tangent_y = -n_y, n_x
        side = 2.0 * ge(torch.addcmul(tangent_x * forward_x, tangent_y, forward_y), 0.0) - 1.0
        w_h = weight * gt(share, 0.1)
        push_x, push_y = _avoid(batch_last(desired_x), batch_last(desired_y), n_x, n_y, w_h, dim=0)
        circulate = AVOID_GAIN * w_h * side
        desired_x = desired_x + (push_x + (circulate * tangent_x).sum(dim=0)).t()
        desired_y = desired_y + (push_y + (circulate * tangent_y).sum(dim=0)).t()
        # Over (under) an obstacle, the depth goal is raised (lowered) by up to the margin.
        climb = ((weight * normal_z).sum(dim=0) * cfg.obstacle_margin_m).t()
        avoiding = torch.maximum(avoiding, weight.amax(dim=0).t())
    steer = select(gt(torch.hypot(desired_x, desired_y), 1e-6), torch.atan2(desired_y, desired_x), state.heading)
    return steer, climb, avoiding


def _avoid(
    desired_x: torch.Tensor,
    desired_y: torch.Tensor,
    normal_x: torch.Tensor,
    normal_y: torch.Tensor,
    weight: torch.Tensor,
    dim: int,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Correction (x, y) of the desired direction for surfaces with unit normals (pointing into free
    water) and ramps `weight`, summed over the surfaces' axis `dim`: inside a margin the component
    of the desired direction into the surface is removed, so the target turns away at its full rate
    at once, and a push of AVOID_GAIN·ramp along the normal is added."""
    into = torch.addcmul(desired_x * normal_x, desired_y, normal_y).neg_().clamp_min_(0.0).mul_(gt(weight, 0.0))
    push = into.add_(weight, alpha=AVOID_GAIN)
    return (push * normal_x).sum(dim=dim), (push * normal_y).sum(dim=dim)


def _ramp(distance: torch.Tensor, margin: float) -> torch.Tensor:
    """0 beyond `margin`, rising linearly to 1 at contact (and staying 1 past it)."""
    if margin <= 0:
        return (distance <= 0).to(distance.dtype)
    return ((margin - distance) / margin).clamp(0.0, 1.0)


def _clamp_depth_goal(depth: torch.Tensor, pos: torch.Tensor, terrain: Terrain) -> torch.Tensor:
    """Keep a depth goal `[B, M]` below the surface and above the local seafloor under `pos: [B, M, 3]`."""
    floor_depth = terrain.depth_at(pos[..., :2])
    return torch.minimum(depth, floor_depth - FLOOR_CLEARANCE_M).clamp_min(SURFACE_CLEARANCE_M)
