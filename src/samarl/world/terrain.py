"""Seafloor: a smooth seeded random height map, read back with batched bilinear interpolation."""

from __future__ import annotations

import dataclasses

import torch

from samarl.tensorstate import TensorState
from samarl.world.config import ArenaConfig
from samarl.world.sampling import randn
from samarl.world.tensorops import channels_first, constant


@dataclasses.dataclass
class Terrain(TensorState):
    """Seafloor depth H(x, y) > 0 on a regular grid; the floor is at z = -H.

    `heights[b, i, j]` is the depth at x = -L/2 + i·L/(G-1), y = -L/2 + j·L/(G-1).
    """

    heights: torch.Tensor  # [B, G, G] seafloor depth [m]
    size_m: float  # arena side L [m]

    @classmethod
    def sample(
        cls,
        cfg: ArenaConfig,
        num_envs: int,
        generator: torch.Generator,
        device: torch.device | str,
    ) -> "Terrain":
        """Draw `num_envs` height maps by spectral synthesis, rescaled to [depth_min_m, depth_max_m].

        White Gaussian noise is shaped in the Fourier domain by an amplitude k^(-β/2), i.e. a
        power spectrum P(k) ∝ k^(-β) (the fractional-Brownian-surface method of Saupe 1988,
        "Algorithms for random fractals"); β = `terrain_smoothness`, larger is smoother.
        """
        g = cfg.terrain_cells
        noise = randn((num_envs, g, g), generator, device)  # [B, G, G]
        freq = torch.fft.fftfreq(g, device=device)  # [G] cycles per cell
        k = torch.sqrt(freq[:, None] ** 2 + freq[None, :] ** 2)  # [G, G]
        amplitude = torch.where(k > 0, k.clamp_min(1e-12) ** (-cfg.terrain_smoothness / 2.0), torch.zeros_like(k))
        field = torch.fft.ifft2(torch.fft.fft2(noise) * amplitude).real  # [B, G, G]
        lo = field.amin(dim=(1, 2), keepdim=True)
        hi = field.amax(dim=(1, 2), keepdim=True)
        unit = (field - lo) / (hi - lo).clamp_min(1e-12)  # [B, G, G] in [0, 1]
        heights = cfg.depth_min_m + (cfg.depth_max_m - cfg.depth_min_m) * unit
        return cls(heights=heights.to(torch.float32), size_m=float(cfg.size_m))

    def depth_at(self, xy: torch.Tensor, worlds: torch.Tensor | None = None) -> torch.Tensor:
        """Seafloor depth H at horizontal points `xy: [B, P, 2]` -> [B, P] (bilinear; clamped at the walls).

        A `[B, P, 3]` position is accepted too; its z is ignored. `worlds`: long [k], the points
        `xy: [k, P, 2]` lie in those worlds (the same values as `self.select(worlds).depth_at(xy)`,
        without copying their height maps).
        """
        p = channels_first(xy, 1)  # [2 or 3, B, P]
        b, g = xy.shape[0], self.heights.shape[1]
        cell = self.size_m / (g - 1)
        offset = self.size_m / 2.0
        gx = ((p[0] + offset) / cell).clamp_(0.0, g - 1.0)  # [B, P] in cell units
        gy = ((p[1] + offset) / cell).clamp_(0.0, g - 1.0)
        ix, iy = gx.floor().clamp_max_(g - 2.0), gy.floor().clamp_max_(g - 2.0)  # lower corner
        fx, fy = gx - ix, gy - iy
        corner = (ix * g + iy).long().reshape(b, 1, -1)  # [B, 1, P] index of (ix, iy) in the flat grid
        # The four corners (ix, iy), (ix + 1, iy), (ix, iy + 1), (ix + 1, iy + 1) in one gather.
        index = (corner + constant((0, g, 1, g + 1), None, corner.device).view(1, 4, 1)).view(b, -1)  # [B, 4P]
        if worlds is None:
            h = torch.gather(self.heights.reshape(b, g * g), 1, index)
        else:
            flat = index + (worlds * (g * g))[:, None]  # into the [B * G * G] heights
            h = self.heights.reshape(-1).index_select(0, flat.view(-1)).view_as(flat)
        h = h.view(b, 4, *gx.shape[1:])
        h00, h10, h01, h11 = h[:, 0], h[:, 1], h[:, 2], h[:, 3]
        gx_ = 1.0 - fx
        return (h00 * gx_ + h10 * fx) * (1.0 - fy) + (h01 * gx_ + h11 * fx) * fy

    def floor_z(self, xy: torch.Tensor, worlds: torch.Tensor | None = None) -> torch.Tensor:
        """z of the seafloor (= -depth) at `xy: [B, P, 2]` -> [B, P] (`worlds`: as in `depth_at`)."""
        return -self.depth_at(xy, worlds)
