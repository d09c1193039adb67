"""Collisions of AUVs with each other, obstacles, the seafloor and the arena's walls and surface.

Solid things (other hulls, obstacles, the seafloor) are hit when the hull sphere of
`collision_radius_m` touches them. The walls and the surface are the boundary of the water volume
the mission may use, so they are crossed when the vehicle's centre leaves it.
"""

from __future__ import annotations

import dataclasses

import torch

from samarl.world.auv import AUVState
from samarl.world.obstacles import Obstacles
from samarl.world.tensorops import as_float, batch_last, channels_first, gt, lt, select
from samarl.world.terrain import Terrain

_PUSH_MARGIN_M = 1e-3  # resolved vehicles end this far clear of the contact, not on it


@dataclasses.dataclass
class CollisionInfo:
    """Which vehicles collide this step, per cause; all `[B, N]` bool."""

    auv: torch.Tensor
    obstacle: torch.Tensor
    seafloor: torch.Tensor
    wall: torch.Tensor
    auv_radius: float

    @property
    def any(self) -> torch.Tensor:
        return self.auv | self.obstacle | self.seafloor | self.wall


def pairwise_squared_distances(pos: torch.Tensor) -> torch.Tensor:
    """|p_i - p_j|^2 of the points `pos: [B, N, 3]`, batch-last: [N (j), N (i), B] (see
    `samarl.world.tensorops.batch_last`; symmetric in i and j)."""
    p = batch_last(pos)  # [3, N, B]
    d = p[0, :, None] - p[0, None]
    out = d * d
    for c in (1, 2):
        d = p[c, :, None] - p[c, None]
        out.addcmul_(d, d)
    return out


def detect_collisions(
    auv_pos: torch.Tensor,
    auv_radius: float,
    obstacles: Obstacles,
    terrain: Terrain,
    arena_size: float,
    alive: torch.Tensor | None = None,
    obstacle_sdf: torch.Tensor | None = None,
    floor_z: torch.Tensor | None = None,
) -> CollisionInfo:
    """Collisions of the vehicles at `auv_pos: [B, N, 3]`; dead vehicles (`alive: [B, N]` False) never collide.

    `obstacle_sdf`, `floor_z`: `obstacles.signed_distance(auv_pos)` and `terrain.floor_z(auv_pos)`,
    if already computed.
    """
    b, n, _ = auv_pos.shape
    live = (
        torch.ones(b, n, dtype=auv_pos.dtype, device=auv_pos.device)
        if alive is None
        else as_float(alive, auv_pos.dtype)
    )
    apart = (1.0 - torch.eye(n, dtype=auv_pos.dtype, device=auv_pos.device))[..., None]
    live_bl = live.t()  # [N, B]
    pair = lt(pairwise_squared_distances(auv_pos), (2.0 * auv_radius) ** 2).mul_(
        live_bl[:, None] * live_bl[None] * apart
    )
    if obstacles.radius.shape[1]:
        sdf = obstacles.signed_distance(auv_pos) if obstacle_sdf is None else obstacle_sdf
        hit_obstacle = lt(sdf.amin(dim=-1), auv_radius)
    else:
        hit_obstacle = torch.zeros_like(live)
    z = channels_first(auv_pos, 1)[2]
    hit_floor = lt(z - (terrain.floor_z(auv_pos) if floor_z is None else floor_z), auv_radius)
    half = arena_size / 2.0
    hit_wall = torch.maximum(gt(auv_pos[..., :2].abs().amax(dim=-1), half), gt(z, 0.0))
    return CollisionInfo(
        auv=(pair.amax(dim=0) > 0).t().contiguous(),
        obstacle=hit_obstacle * live > 0,
        seafloor=hit_floor * live > 0,
        wall=hit_wall * live > 0,
        auv_radius=float(auv_radius),
    )


def resolve_collisions(
    state: AUVState,
    info: CollisionInfo,
    obstacles: Obstacles,
    terrain: Terrain,
    arena_size: float,
) -> AUVState:
    """Push colliding vehicles back into free water and stop them (surge and water velocity zero).

    In order: hulls that overlap move apart along their line of centres by half the overlap each;
    vehicles in an obstacle move out along its surface normal; vehicles in the seafloor rise
    above it; finally positions are clamped inside the walls and below the surface.

    Only the worlds with a collision are touched, and each push only in the worlds with a contact
    of its kind, so the usual step, with few or no collisions, costs almost nothing here. A push
    moves nothing where its kind of contact is absent (its displacement is exactly zero there), so
    skipping those worlds changes no value.
    """
    worlds = torch.nonzero(info.any.any(dim=-1)).squeeze(-1)  # [k]
    if len(worlds) == 0:
        return state
    every = len(worlds) == state.pos.shape[0]  # then no world is gathered or scattered
    rows = (lambda t: t) if every else (lambda t: t[worlds])  # noqa: E731
    dtype = state.pos.dtype
    r = info.auv_radius
    pos = state.pos.clone() if every else state.pos[worlds]  # [k, N, 3]
    bumped = rows(info.auv)
    hulls = torch.nonzero(bumped.any(dim=-1)).squeeze(-1)
    if len(hulls):
        pos[hulls] = _part_hulls(pos[hulls], as_float(bumped[hulls], dtype), r)
    if obstacles.radius.shape[1]:
        inside = rows(info.obstacle)
        stuck = torch.nonzero(inside.any(dim=-1)).squeeze(-1)
        if len(stuck) == len(worlds) and every:
            distance, towards = obstacles.nearest(pos)
            depth_in = (r + _PUSH_MARGIN_M - distance).clamp_min_(0.0).mul_(as_float(inside, dtype))
            pos = pos - depth_in[..., None] * towards
        elif len(stuck):
            distance, towards = obstacles.select(worlds[stuck]).nearest(pos[stuck])
            depth_in = (r + _PUSH_MARGIN_M - distance).clamp_min_(0.0).mul_(as_float(inside[stuck], dtype))
            pos[stuck] = pos[stuck] - depth_in[..., None] * towards

    floor = terrain.floor_z(pos, None if every else worlds) + (r + _PUSH_MARGIN_M)
    z = select(as_float(rows(info.seafloor), dtype), torch.maximum(pos[..., 2], floor), pos[..., 2])
    half = arena_size / 2.0
    pos = torch.stack([pos[..., 0].clamp(-half, half), pos[..., 1].clamp(-half, half), z.clamp_max(0.0)], dim=-1)

    keep = 1.0 - as_float(rows(info.any), dtype)
    vel_water = rows(state.vel_water) * keep[..., None]
    out = {
        "pos": pos,
        "surge": rows(state.surge) * keep,
        "vel_water": vel_water,
        "vel_ground": rows(state.vel_ground) - rows(state.vel_water) + vel_water,
    }
    # Only these fields change: the others stay shared with `state`.
    if every:
        return dataclasses.replace(state, **out)
    return dataclasses.replace(
        state, **{name: getattr(state, name).index_put((worlds,), value) for name, value in out.items()}
    )


def _part_hulls(pos: torch.Tensor, bumped: torch.Tensor, r: float) -> torch.Tensor:
    """Positions `[k, N, 3]` after each vehicle of an overlapping pair (both `bumped`, 0/1 [k, N])
    moved half the overlap away from the other, hulls of radius `r`."""
    dtype, n = pos.dtype, pos.shape[1]
    p = channels_first(pos, 1)
    delta = [p[c, :, :, None] - p[c, :, None, :] for c in range(3)]  # [k, N, N] from j to i
    dist = torch.hypot(torch.hypot(delta[0], delta[1]), delta[2])
    apart = 1.0 - torch.eye(n, dtype=dtype, device=pos.device)
    push = (
        (2.0 * r - dist)
        .clamp_min_(0.0)
        .mul_(0.5)
        .add_(_PUSH_MARGIN_M)
        .mul_(bumped[:, :, None] * bumped[:, None, :] * apart)
    )
    far = gt(dist, 1e-9)
    along = push * far / dist.clamp_min(1e-9)  # per metre of delta
    # Coincident hulls part along ±x by index order.
    index = torch.arange(n, device=pos.device)
    fallback_x = push * (1.0 - far) * torch.sign((index[:, None] - index[None, :]).to(dtype))
    moved = [p[c] + (along * delta[c]).sum(-1) for c in range(3)]
    moved[0] = moved[0] + fallback_x.sum(-1)
    return torch.stack(moved, dim=-1)
