"""Ocean current: Gauss-Markov background, gusts, drifting Lamb-Oseen vortices, shear with depth.

The current is horizontal (z component zero) and is the sum, scaled by the depth shear, of

* a spatially uniform background of speed V and direction β. V is a first-order Gauss-Markov
  process about the mean speed, V' + μ(V - V̄) = w, saturated to [0, V_max] (Fossen 2011, §8.3);
  β random-walks slowly;
* a spatially uniform gust vector, a second, faster Gauss-Markov process;
* `vortex_count` Lamb-Oseen vortices (Oseen 1911; Lamb 1932, Hydrodynamics, diffusion of a line vortex),
  v_θ(r) = Γ / (2πr) · (1 - exp(-r² / r_c²)), drifting at constant speed and bouncing off the walls;
* shear: the sum is scaled by max(0, 1 - shear_per_100m · depth / 100).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable

import torch

from samarl.tensorstate import TensorState
from samarl.world.config import CurrentConfig
from samarl.world.sampling import randn, uniform, uniform_angle


def _lamb_oseen_peak() -> tuple[float, float]:
    """(x*, f(x*)) of f(x) = (1 - exp(-x²)) / x, the Lamb-Oseen profile in units of Γ/(2π r_c).

    f'(x) = 0 gives exp(s) = 1 + 2s with s = x²; solved by Newton's method.
    """
    s = 1.25
    for _ in range(50):
        s -= (math.exp(s) - 1.0 - 2.0 * s) / (math.exp(s) - 2.0)
    x = math.sqrt(s)
    return x, (1.0 - math.exp(-s)) / x


LAMB_OSEEN_PEAK_RADIUS, LAMB_OSEEN_PEAK_FACTOR = _lamb_oseen_peak()
"""The swirl peaks at r = 1.1209·r_c with v_θ = 0.6382 · Γ / (2π r_c)."""


def lamb_oseen_circulation(peak_speed_m_s: float, core_radius_m: float) -> float:
    """Circulation Γ [m²/s] whose Lamb-Oseen swirl peaks at `peak_speed_m_s`."""
    return 2.0 * math.pi * core_radius_m * peak_speed_m_s / LAMB_OSEEN_PEAK_FACTOR


@dataclasses.dataclass
class OceanCurrent(TensorState):
    """The current field of B worlds; `cfg` and `arena_size` are shared by all of them."""

    speed: torch.Tensor  # [B] background speed V [m/s]
    direction: torch.Tensor  # [B] background direction β [rad], from +x towards +y
    gust: torch.Tensor  # [B, 2] gust velocity [m/s]
    vortex_pos: torch.Tensor  # [B, V, 2] vortex centres [m]
    vortex_vel: torch.Tensor  # [B, V, 2] vortex drift [m/s]
    vortex_circulation: torch.Tensor  # [B, V] signed Γ [m²/s] (> 0 counter-clockwise)
    cfg: CurrentConfig
    arena_size: float

    @classmethod
    def sample(
        cls,
        cfg: CurrentConfig,
        arena_size: float,
        num_envs: int,
        generator: torch.Generator,
        device: torch.device | str,
    ) -> "OceanCurrent":
        """Draw B current fields with every process at its stationary distribution."""
        b, v = num_envs, cfg.vortex_count
        speed = cfg.mean_speed_m_s + _speed_std(cfg) * randn((b,), generator, device)
        half = arena_size / 2.0
        drift_dir = uniform_angle((b, v), generator, device)
        spin = torch.where(uniform((b, v), 0.0, 1.0, generator, device) < 0.5, -1.0, 1.0)
        gamma = lamb_oseen_circulation(cfg.vortex_peak_speed_m_s, cfg.vortex_core_radius_m)
        return cls(
            speed=speed.clamp(0.0, cfg.max_speed_m_s),
            direction=uniform_angle((b,), generator, device),
            gust=cfg.gust_speed_m_s * randn((b, 2), generator, device),
            vortex_pos=uniform((b, v, 2), -half, half, generator, device),
            vortex_vel=cfg.vortex_drift_m_s * torch.stack([drift_dir.cos(), drift_dir.sin()], dim=-1),
            vortex_circulation=gamma * spin,
            cfg=cfg,
            arena_size=float(arena_size),
        )

    def step(self, dt: float, generator: torch.Generator) -> "OceanCurrent":
        """Advance every process by `dt` seconds (exact discretisation of the Gauss-Markov processes)."""
        cfg, dev = self.cfg, self.speed.device
        b = self.speed.shape[0]
        # V' + μ(V - V̄) = w, discretised exactly: x_{k+1} = a x_k + σ sqrt(1 - a²) ε, a = exp(-μ dt).
        a = math.exp(-dt / cfg.time_constant_s)
        fluct = a * (self.speed - cfg.mean_speed_m_s) + _speed_std(cfg) * math.sqrt(1.0 - a * a) * randn(
            (b,), generator, dev
        )
        speed = (cfg.mean_speed_m_s + fluct).clamp(0.0, cfg.max_speed_m_s)  # Fossen 2011 §8.3 saturation
        direction = self.direction + math.radians(cfg.direction_noise_deg_s) * math.sqrt(dt) * randn(
            (b,), generator, dev
        )
        ag = math.exp(-dt / cfg.gust_time_constant_s)
        gust = ag * self.gust + cfg.gust_speed_m_s * math.sqrt(1.0 - ag * ag) * randn((b, 2), generator, dev)

        # Vortices drift straight and reflect off the walls.
        half = self.arena_size / 2.0
        pos = self.vortex_pos + dt * self.vortex_vel
        over, under = pos > half, pos < -half
        pos = torch.where(over, 2.0 * half - pos, torch.where(under, -2.0 * half - pos, pos))
        vel = torch.where(over | under, -self.vortex_vel, self.vortex_vel)
        return dataclasses.replace(self, speed=speed, direction=direction, gust=gust, vortex_pos=pos, vortex_vel=vel)

    def background_velocity(self) -> torch.Tensor:
        """Gauss-Markov background plus gust, before shear: `[B, 2]`."""
        return self.speed[:, None] * torch.stack([self.direction.cos(), self.direction.sin()], dim=-1) + self.gust

    def velocity_at(self, pos: torch.Tensor) -> torch.Tensor:
        """Current velocity `[B, P, 3]` at `pos: [B, P, 3]` (horizontal, z component 0)."""
        return self.velocity_field()(pos)

    def velocity_field(self) -> Callable[[torch.Tensor], torch.Tensor]:
        """`velocity_at` with the spatially uniform part evaluated once, for the substeps of a step."""
        flow = self.background_velocity()
        flow = torch.cat([flow, torch.zeros_like(flow[:, :1])], dim=-1)[:, None, :]  # [B, 1, 3], z = 0
        shear_per_m = self.cfg.shear_per_100m / 100.0
        vortices = self.vortex_pos.shape[1] > 0
        if vortices:
            rc2 = self.cfg.vortex_core_radius_m**2
            centre = self.vortex_pos[:, None, :, :]  # [B, 1, V, 2]
            strength = self.vortex_circulation[:, None, :] / (2.0 * math.pi * rc2)  # [B, 1, V]

        def at(pos: torch.Tensor) -> torch.Tensor:
            total = flow
            if vortices:
                delta = pos[:, :, None, :2] - centre  # [B, P, V, 2]
                s = (delta * delta).sum(-1).div_(rc2).clamp_min_(1e-30)  # [B, P, V] (r / r_c)²
                # v_θ / r = Γ/(2π r_c²) · (1 - e^{-s}) / s, finite at the centre (solid-body core).
                omega = strength * torch.expm1(-s).div_(s).neg_()
                swirl_x = -(omega * delta[..., 1]).sum(-1)
                swirl_y = (omega * delta[..., 0]).sum(-1)
                total = flow + torch.stack([swirl_x, swirl_y, torch.zeros_like(swirl_x)], dim=-1)
            # Shear: max(0, 1 - shear_per_100m · depth / 100), depth = max(0, -z).
            shear = pos[..., 2].clamp_max(0.0).mul_(shear_per_m).add_(1.0).clamp_min_(0.0)
            return torch.mul(total, shear[..., None], out=torch.empty_like(pos))  # in the memory layout of pos

        return at


def _speed_std(cfg: CurrentConfig) -> float:
    """Stationary std of V: w integrated over one time constant has std `speed_noise_m_s`, so
    σ_w² = noise² / T and Var V = σ_w² / (2μ) = noise² / 2."""
    return cfg.speed_noise_m_s / math.sqrt(2.0)
