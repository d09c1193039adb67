"""Obstacles: seamount peaks and rocks as spheres or vertical cylinders rising from the seafloor.

Everything is a signed distance function (SDF; Hart 1996, "Sphere tracing"), evaluated for every
point against every obstacle at once, so collisions, the nearest-obstacle observation, target
avoidance and acoustic shadowing share one geometry.
"""

from __future__ import annotations

import dataclasses
import math

import torch

from samarl.tensorstate import TensorState
from samarl.world.config import ObstacleConfig
from samarl.world.sampling import randint, uniform
from samarl.world.tensorops import as_float, batch_last, ge, gt, le, lt, reverse_dims, select
from samarl.world.terrain import Terrain

_CANDIDATES = 32  # placement tries per obstacle slot, drawn at once
_EPS = 1e-9


@dataclasses.dataclass
class Obstacles(TensorState):
    """K padded obstacle slots per world; a slot is used when `active`.

    A sphere has its centre at `center`. A cylinder is vertical, of radius `radius`, with its axis
    through `center` (x, y) and its flat top at z = `center` z; it extends down into the seafloor.
    """

    center: torch.Tensor  # [B, K, 3] [m]
    radius: torch.Tensor  # [B, K] [m]
    is_cylinder: torch.Tensor  # [B, K] bool
    active: torch.Tensor  # [B, K] bool

    @classmethod
    def sample(
        cls,
        cfg: ObstacleConfig,
        terrain: Terrain,
        arena_size: float,
        num_envs: int,
        generator: torch.Generator,
        device: torch.device | str,
        keep_out: torch.Tensor | None = None,
        keep_out_radius: float | None = None,
    ) -> "Obstacles":
        """Draw count_min..count_max obstacles per world, each clear of the `keep_out: [B, P, 3]` points.

        Every slot draws `_CANDIDATES` positions and keeps the first whose surface lies at least
        `keep_out_radius` (default `cfg.clearance_m`) from every keep-out point; a slot without
        one stays inactive (rare, and only in crowded scenes). Obstacles may overlap each other,
        which makes compound seamounts. The top (cylinder) or centre (sphere) depth is drawn in
        `cfg.top_depth_m` and never below the local seafloor of `terrain`.
        """
        b, k, c = num_envs, cfg.count_max, _CANDIDATES
        if terrain.heights.shape[0] != b:
            raise ValueError(f"terrain has {terrain.heights.shape[0]} worlds, expected num_envs={b}")
        clearance = cfg.clearance_m if keep_out_radius is None else keep_out_radius
        half = arena_size / 2.0
        count = randint((b,), cfg.count_min, cfg.count_max, generator, device)  # [B]
        slot_used = torch.arange(k, device=device)[None, :] < count[:, None]  # [B, K]

        radius = uniform((b, k, c), cfg.radius_min_m, cfg.radius_max_m, generator, device)  # [B, K, C]
        xy = uniform((b, k, c, 2), -1.0, 1.0, generator, device) * (half - radius)[..., None]
        top_depth = uniform((b, k, c), cfg.top_depth_m[0], cfg.top_depth_m[1], generator, device)
        floor_depth = terrain.depth_at(xy.reshape(b, k * c, 2)).reshape(b, k, c)
        top_depth = torch.minimum(top_depth, floor_depth)
        if set(cfg.kinds) == {"sphere", "cylinder"}:
            is_cyl = uniform((b, k, c), 0.0, 1.0, generator, device) < 0.5
        else:
            is_cyl = torch.full((b, k, c), cfg.kinds[0] == "cylinder", device=device)
        center = torch.cat([xy, -top_depth[..., None]], dim=-1)  # [B, K, C, 3]

        valid = torch.ones(b, k, c, dtype=torch.bool, device=device)
        if keep_out is not None and keep_out.shape[1] > 0:
            candidates = cls(
                center=center.reshape(b, k * c, 3),
                radius=radius.reshape(b, k * c),
                is_cylinder=is_cyl.reshape(b, k * c),
                active=torch.ones(b, k * c, dtype=torch.bool, device=device),
            )
            gap = candidates.signed_distance(keep_out).amin(dim=1)  # [B, K*C]
            valid = (gap >= clearance).reshape(b, k, c)
        first = valid.to(torch.int8).argmax(dim=-1, keepdim=True)  # [B, K, 1] first valid candidate

        def pick(x: torch.Tensor) -> torch.Tensor:
            idx = first if x.dim() == 3 else first[..., None].expand(b, k, 1, x.shape[-1])
            return torch.gather(x, 2, idx).squeeze(2)

        return cls(
            center=pick(center),
            radius=pick(radius),
            is_cylinder=pick(is_cyl),
            active=slot_used & valid.any(dim=-1),
        )

    # The geometry runs batch-last (see `samarl.world.tensorops.batch_last`): points as [3, P, B],
    # obstacle slots as [K, B], pairs as [K, P, B]; results are returned as [B, P, K] views.
    def _slots(self, dtype: torch.dtype) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Centres [3, K, 1, B], radii, 0/1 cylinder flags, and 0 / +inf for active / inactive slots [K, 1, B]."""
        center = batch_last(self.center)[:, :, None, :]
        radius = batch_last(self.radius)[:, None, :]
        cylinder = batch_last(as_float(self.is_cylinder, dtype))[:, None, :]
        inactive = batch_last(torch.where(self.active, 0.0, math.inf).to(dtype))[:, None, :]
        return center, radius, cylinder, inactive

    def _sdf(
        self,
        p: torch.Tensor,
        center: torch.Tensor,
        radius: torch.Tensor,
        cylinder: torch.Tensor,
        inactive: torch.Tensor,
    ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor, torch.Tensor]]:
        """Signed distance [K, P, B] of batch-last points p [3, P, B], and the offsets dx, dy, dz."""
        dx, dy, dz = p[0] - center[0], p[1] - center[1], p[2] - center[2]  # [K, P, B]
        rho = torch.hypot(dx, dy)
        sphere = torch.hypot(rho, dz).sub_(radius)
        d_h = rho.sub_(radius)
        cyl = torch.hypot(d_h.clamp_min(0.0), dz.clamp_min(0.0)).add_(torch.maximum(d_h, dz).clamp_max_(0.0))
        return select(cylinder, cyl, sphere).add_(inactive), (dx, dy, dz)

    def signed_distance(self, pos: torch.Tensor) -> torch.Tensor:
        """Signed distance `[B, P, K]` from `pos: [B, P, 3]` to each obstacle surface (< 0 inside, +inf if inactive).

        Sphere: |p - c| - r. Cylinder capped at the top, open below (Quilez, "distance functions"):
        d = |max(d_h, d_v, 0)| + min(max(d_h, d_v), 0) with d_h = rho - r, d_v = z - z_top.
        Computed per component, without any [B, P, K, 3] intermediate, because this runs for every
        AUV several times per step. The result is a view of batch-last [K, P, B] memory.
        """
        sdf, _ = self._sdf(batch_last(pos), *self._slots(pos.dtype))
        return reverse_dims(sdf)

    def _normal(
        self, dx: torch.Tensor, dy: torch.Tensor, dz: torch.Tensor, radius: torch.Tensor, cylinder: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Outward unit SDF gradient (x, y, z components) at offsets dx, dy, dz from one obstacle per
        point, of `radius` and 0/1 `cylinder` (all broadcastable to one shape)."""
        rho = torch.hypot(dx, dy)
        dist = torch.hypot(rho, dz)
        # Sphere: the radial direction, straight up at the centre.
        far = gt(dist, _EPS)
        inv = far / dist.clamp_min(_EPS)
        sphere = (dx * inv, dy * inv, select(far, dz * inv, torch.ones_like(dz)))
        # Cylinder: radial direction in the horizontal plane (+x on the axis), up over the top.
        off_axis = gt(rho, _EPS)
        inv_rho = off_axis / rho.clamp_min(_EPS)
        radial_x = select(off_axis, dx * inv_rho, torch.ones_like(dx))
        radial_y = dy * inv_rho
        d_h = rho - radius
        out_h, out_v = d_h.clamp_min(0.0), dz.clamp_min(0.0)
        outside = torch.hypot(out_h, out_v)
        out = gt(outside, _EPS)
        inv_out = 1.0 / outside.clamp_min(_EPS)
        side = gt(d_h, dz)  # inside: the nearer of the wall (radial) and the top (up)
        w_h = select(out, out_h * inv_out, side)  # weight of the radial direction
        w_v = select(out, out_v * inv_out, 1.0 - side)  # weight of up
        cyl = (radial_x * w_h, radial_y * w_h, w_v)
        return tuple(select(cylinder, c, s) for c, s in zip(cyl, sphere))

    def distance_and_normal(self, pos: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """SDF `[B, P, K]` of `pos: [B, P, 3]` to every slot, and its outward unit gradient `[B, P, K, 3]`
        (views of batch-last [K, P, B] and [3, K, P, B] memory)."""
        center, radius, cylinder, inactive = self._slots(pos.dtype)
        sdf, (dx, dy, dz) = self._sdf(batch_last(pos), center, radius, cylinder, inactive)
        normal = torch.stack(self._normal(dx, dy, dz, radius, cylinder))
        return reverse_dims(sdf), reverse_dims(normal)

    def nearest(self, pos: torch.Tensor, sdf: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Distance `[B, P]` to the nearest obstacle surface and the unit vector `[B, P, 3]` towards it.

        The direction is minus the SDF gradient of the nearest obstacle: from the point towards the
        closest surface point when outside. With no active obstacle the distance is +inf and the
        direction zero. Only the nearest obstacle's gradient is evaluated. `sdf`: the
        `signed_distance` of `pos`, if already computed.
        """
        K = self.radius.shape[1]
        if K == 0:  # a world without obstacle slots
            return torch.full(pos.shape[:2], float("inf"), device=pos.device), torch.zeros_like(pos)
        sdf = batch_last(self.signed_distance(pos) if sdf is None else sdf)  # [K, P, B]
        distance = sdf.amin(dim=0)  # [P, B]
        # The first slot at that distance (all of them when none is active, which gives slot 0).
        slot = torch.arange(K, dtype=sdf.dtype, device=sdf.device)[:, None, None]
        index = torch.addcmul(slot, gt(sdf, distance), torch.full_like(slot, K)).amin(dim=0).long()  # [P, B]
        p = batch_last(pos)  # [3, P, B]
        center = batch_last(self.center)  # [3, K, B]
        n = self._normal(
            p[0] - torch.gather(center[0], 0, index),
            p[1] - torch.gather(center[1], 0, index),
            p[2] - torch.gather(center[2], 0, index),
            torch.gather(batch_last(self.radius), 0, index),
            torch.gather(batch_last(as_float(self.is_cylinder, pos.dtype)), 0, index),
        )
        towards = -lt(distance, math.inf)
        direction = torch.stack([c * towards for c in n])  # [3, P, B]
        return distance.t().contiguous(), batch_last(direction)

    def segment_blocked(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        """Whether the straight segment a_p -> b_q crosses an active obstacle: `a: [B, P, 3]`, `b: [B, Q, 3]` -> `[B, P, Q]`."""
        P, Q = a.shape[1], b.shape[1]
        a_pq = a[:, :, None, :].expand(-1, -1, Q, -1).reshape(a.shape[0], P * Q, 3)
        b_pq = b[:, None, :, :].expand(-1, P, -1, -1).reshape(b.shape[0], P * Q, 3)
        return self.path_blocked(a_pq, b_pq).view(a.shape[0], P, Q)

    def path_blocked(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        """Whether segment a_s -> b_s crosses an active obstacle, pairwise: `a, b: [B, S, 3]` -> `[B, S]`
        bool; `a` may also be `[B, 1, 3]`, one start for all S segments of a world (a sender).

        `path_blocked_exact` decides each pair, behind a broad phase: a sphere or a vertical cylinder
        of radius r can only cut a segment whose horizontal projection passes within r of its centre
        (axis), so the exact test runs only on those (segment, obstacle) pairs, usually a small share
        of them. The result is the same, bit for bit: the exact test of a pair reads only that pair.

        The broad phase works batch-last ([K, S, B], so the elementwise kernels run over the long
        batch) and takes its pairs in (b, s, k) order.
        """
        B, S, _ = b.shape
        if self.radius.shape[1] == 0:  # a world without obstacle slots
            return torch.zeros(B, S, dtype=torch.bool, device=b.device)
        start = batch_last(a)  # [3, 1 or S, B]
        d = batch_last(b) - start  # [3, S, B]
        dx, dy = d[0], d[1]  # [S, B]
        center = batch_last(self.center)  # [3, K, B]
        wx = center[0].unsqueeze(1) - start[0]  # [K, 1 or S, B]
        wy = center[1].unsqueeze(1) - start[1]
        t = wx * dx  # [K, S, B]
        t += wy * dy
        t /= (dx * dx + dy * dy).clamp_min(1e-9)
        t.clamp_(0.0, 1.0)
        gx = wx - t * dx
        gy = wy - t.mul_(dy)
        # An inactive slot gets r^2 = -1, which no squared distance is below.
        r2 = batch_last(torch.where(self.active, self.radius * self.radius, -1.0)).unsqueeze(1)
        near = le(gx.mul_(gx).add_(gy.mul_(gy)), r2)  # [K, S, B] 0/1
        # The near pairs in (b, s, k) order: the segments near any obstacle, then their obstacles.
        w, s = near.amax(0).t().nonzero(as_tuple=True)
        j, k = near[:, s, w].t().nonzero(as_tuple=True)
        w, s = w[j], s[j]
        candidate = Obstacles(
            center=self.center[w, k].unsqueeze(1),
            radius=self.radius[w, k].unsqueeze(1),
            is_cylinder=self.is_cylinder[w, k].unsqueeze(1),
            active=torch.ones_like(w, dtype=torch.bool).unsqueeze(1),
        )
        hit = candidate.path_blocked_exact(a.expand(B, S, 3)[w, s].unsqueeze(1), b[w, s].unsqueeze(1)).squeeze(1)
        return torch.zeros(B, S, device=b.device).index_put_((w, s), hit.float(), accumulate=True) > 0

    def path_blocked_exact(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        """`path_blocked` without its broad phase: every (segment, obstacle) pair is tested,
        `a, b: [B, S, 3]` -> `[B, S]` bool.

        Written in scalar algebra on batch-last [K, S, B] tensors (no [B, S, K, 3] intermediates):
        with w = a - c and d = b - a, the squared distance from the centre along the segment is
        |w|^2 + 2t (w.d) + t^2 |d|^2.
        Sphere: its minimum over t in [0, 1] is at most r^2 (Ericson 2005, "Real-Time Collision
        Detection", §5.3.2).
        Cylinder: the t-interval where the horizontal part of that quadratic is at most r^2 must
        overlap the t-interval where the segment is below the top, inside [0, 1].
        """
        if self.radius.shape[1] == 0:  # a world without obstacle slots
            return torch.zeros(a.shape[:2], dtype=torch.bool, device=a.device)
        center, radius, cylinder, inactive = self._slots(a.dtype)
        start = batch_last(a)  # [3, S, B]
        d = batch_last(b) - start
        wx, wy, wz = start[0] - center[0], start[1] - center[1], start[2] - center[2]  # [K, S, B]
        dx, dy, dz = d[0], d[1], d[2]  # [S, B]
        r2 = radius * radius  # [K, 1, B]

        # Sphere.
        wd_h = torch.addcmul(wx * dx, wy, dy)
        wd = torch.addcmul(wd_h, wz, dz)
        dd_h = torch.addcmul(dx * dx, dy, dy)
        dd = torch.addcmul(dd_h, dz, dz)
        ww_h = torch.addcmul(wx * wx, wy, wy)
        t = (-wd / dd.clamp_min(_EPS)).clamp_(0.0, 1.0)
        hit_sphere = le(torch.addcmul(ww_h, wz, wz).add_(t * torch.addcmul(2.0 * wd, t, dd)), r2)

        # Cylinder, horizontal: dd_h t^2 + 2 wd_h t + (ww_h - r^2) <= 0.
        qc = ww_h - r2
        disc = wd_h * wd_h - dd_h * qc
        sq = torch.sqrt(disc.clamp_min(0.0))
        vertical = lt(dd_h, _EPS)  # [S, B] a vertical segment: inside the radius for all t or for none
        inv = 1.0 / dd_h.clamp_min(_EPS)
        t1 = ((-wd_h - sq) * inv).clamp_min_(0.0).mul_(1.0 - vertical)
        t2 = torch.lerp(((-wd_h + sq) * inv).clamp_max_(1.0), torch.ones_like(qc), vertical)
        radial_ok = select(vertical, le(qc, 0.0), ge(disc, 0.0))
        # Below the top: wz + t dz <= 0.
        flat = lt(dz.abs(), _EPS)
        t_top = -wz / torch.lerp(dz, torch.ones_like(dz), flat)
        descending, ascending = lt(dz, -_EPS), gt(dz, _EPS)
        z_lo = t_top * descending - 2.0 * (1.0 - descending)
        z_lo = select(flat * gt(wz, 0.0), torch.full_like(z_lo, 2.0), z_lo)  # level and above the top
        z_hi = t_top * ascending + 2.0 * (1.0 - ascending)
        hit_cyl = radial_ok * le(torch.maximum(t1, z_lo), torch.minimum(t2, z_hi))

        hit = select(cylinder, hit_cyl, hit_sphere) * lt(inactive, 1.0)
        return (hit.amax(dim=0) > 0).t().contiguous()
