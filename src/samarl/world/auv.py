"""AUV dynamics: a REMUS-100-class vehicle (Prestero 2001; Fossen 2011) and the paper's particle.

Both integrate one substep of the B×N vehicles at once. Angles: yaw ψ from +x towards +y (x east,
y north), pitch θ > 0 nose up (climbing), so the body axis is [cosθ cosψ, cosθ sinψ, sinθ].
"""

from __future__ import annotations

import dataclasses
import math

import torch

from samarl.tensorstate import TensorState
from samarl.world.config import AUVConfig
from samarl.world.tensorops import channels_first, channels_last, lt, wrap_angle, wrap_angle_

GRAVITY_M_S2 = 9.81


@dataclasses.dataclass
class AUVState(TensorState):
    pos: torch.Tensor  # [B, N, 3] position [m]
    yaw: torch.Tensor  # [B, N] ψ [rad]
    pitch: torch.Tensor  # [B, N] θ [rad]
    surge: torch.Tensor  # [B, N] u, speed through the water along the body axis [m/s]
    yaw_rate: torch.Tensor  # [B, N] r [rad/s]
    pitch_rate: torch.Tensor  # [B, N] q [rad/s]
    vel_water: torch.Tensor  # [B, N, 3] velocity through the water [m/s]
    vel_ground: torch.Tensor  # [B, N, 3] velocity over ground = vel_water + current [m/s]

    @classmethod
    def at_rest(cls, pos: torch.Tensor, yaw: torch.Tensor | None = None) -> "AUVState":
        """Vehicles at `pos: [B, N, 3]` with zero speed and pitch, heading `yaw: [B, N]` (default 0)."""
        zeros = torch.zeros(pos.shape[:-1], dtype=pos.dtype, device=pos.device)
        return cls(
            pos=pos.clone(),
            yaw=zeros.clone() if yaw is None else yaw.clone(),
            pitch=zeros.clone(),
            surge=zeros.clone(),
            yaw_rate=zeros.clone(),
            pitch_rate=zeros.clone(),
            vel_water=torch.zeros_like(pos),
            vel_ground=torch.zeros_like(pos),
        )

    def packed_rates(self) -> torch.Tensor:
        """[3, B, N]: surge, yaw rate, pitch rate (the packed form of `auv_substep`)."""
        return torch.stack((self.surge, self.yaw_rate, self.pitch_rate))

    def packed_angles(self) -> torch.Tensor:
        """[2, B, N]: yaw, pitch."""
        return torch.stack((self.yaw, self.pitch))

    @classmethod
    def from_packed(
        cls,
        pos: torch.Tensor,
        rates: torch.Tensor,
        angles: torch.Tensor,
        vel_water: torch.Tensor,
        vel_ground: torch.Tensor,
    ) -> "AUVState":
        """The state of channel-first pos, vel_water, vel_ground [3, B, N] (stored [B, N, 3]) whose
        scalar fields are the rows of `rates` and `angles` (views, no copy)."""
        vector = lambda t: channels_last(t, 1).contiguous()  # noqa: E731
        return cls(
            pos=vector(pos),
            yaw=angles[0],
            pitch=angles[1],
            surge=rates[0],
            yaw_rate=rates[1],
            pitch_rate=rates[2],
            vel_water=vector(vel_water),
            vel_ground=vector(vel_ground),
        )


def body_axis(yaw: torch.Tensor, pitch: torch.Tensor) -> torch.Tensor:
    """Unit forward axis `[..., 3]` at `yaw`, `pitch` (Euler-angle kinematics, Fossen 2011 ch. 2; z up)."""
    cp = pitch.cos()
    return torch.stack([cp * yaw.cos(), cp * yaw.sin(), pitch.sin()], dim=-1)


def drag_factor(cfg: AUVConfig) -> float:
    """k of the axial drag D = k·u|u| = ½ ρ C_d A u|u| with A = π (d/2)² (Prestero 2001, axial drag)."""
    area = math.pi * (cfg.diameter_m / 2.0) ** 2
    return 0.5 * cfg.water_density_kg_m3 * cfg.drag_coefficient * area


def restoring_moment_factor(cfg: AUVConfig) -> float:
    """W·BG [N·m] of the pitch restoring moment W·BG·sinθ of a neutrally buoyant hull (Fossen 2011, §4.1)."""
    return cfg.mass_kg * GRAVITY_M_S2 * cfg.metacentric_bg_m


class VehicleModel:
    """The constants of one substep `dt` of `auv_step`, computed once per configuration.

    The vehicle's three subsystems share one update, so its state is packed channel-first:
    rates [3, B, N] = (u, r, q), angles [2, B, N] = (psi, theta), drive [3, B, N] = (thrust,
    yaw torque, pitch torque); a per-channel constant is a [3, 1, 1] tensor, which broadcasts
    over contiguous [B, N] rows.
    """

    def __init__(self, cfg: AUVConfig, dt: float, device: torch.device | str, dtype: torch.dtype = torch.float32):
        m = cfg.mass_kg + cfg.added_mass_surge_kg
        channels = lambda *v: torch.tensor(v, dtype=dtype, device=device).view(3, 1, 1)  # noqa: E731
        self.dt = float(dt)
        # rate' = (rate + dt (drive - restoring) / inertia) / (1 + dt (damping + k|u|) / inertia)
        self.dt_over_inertia = channels(dt / m, dt / cfg.yaw_inertia_kg_m2, dt / cfg.pitch_inertia_kg_m2)
        self.restoring = restoring_moment_factor(cfg) * dt / cfg.pitch_inertia_kg_m2  # of sin(theta), in q
        self.damping = channels(
            1.0,
            1.0 + dt * cfg.yaw_damping_n_m_s / cfg.yaw_inertia_kg_m2,
            1.0 + dt * cfg.pitch_damping_n_m_s / cfg.pitch_inertia_kg_m2,
        )
        self.drag = channels(dt * drag_factor(cfg) / m, 0.0, 0.0)  # of |u|
        max_r, max_q = math.radians(cfg.max_yaw_rate_deg_s), math.radians(cfg.max_pitch_rate_deg_s)
        self.rate_limit = channels(math.inf, max_r, max_q)
        self.neg_rate_limit = -self.rate_limit
        self.max_pitch = math.radians(cfg.max_pitch_deg)


def auv_substep(
    pos: torch.Tensor,
    rates: torch.Tensor,
    angles: torch.Tensor,
    drive: torch.Tensor,
    current: torch.Tensor,
    model: VehicleModel,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """`auv_step` on packed channel-first tensors (see `VehicleModel`): pos [3, B, N], rates
    [3, B, N], angles [2, B, N], drive [3, B, N], current [3, B, N] -> (pos, rates, angles,
    vel_water, vel_ground), new tensors, vectors [3, B, N]."""
    dt = model.dt
    accel = torch.addcmul(rates, drive, model.dt_over_inertia)
    accel[2].add_(angles[1].sin(), alpha=-model.restoring)
    rates = accel / torch.addcmul(model.damping, rates.abs(), model.drag)
    rates = torch.minimum(torch.maximum(rates, model.neg_rate_limit), model.rate_limit)
    angles = torch.add(angles, rates[1:], alpha=dt)
    wrap_angle_(angles[0])
    pitch = angles[1]
    # At the pitch stop the vehicle cannot keep rotating outward: q is zeroed where the step
    # reaches the stop (it can only get there rotating towards it).
    rates[2].mul_(lt(pitch.abs(), model.max_pitch))
    pitch.clamp_(-model.max_pitch, model.max_pitch)

    cos, sin = angles.cos(), angles.sin()
    u = rates[0]
    u_h = u * cos[1]
    vel_water = torch.stack((u_h * cos[0], u_h * sin[0], u * sin[1]))
    vel_ground = vel_water + current
    return torch.add(pos, vel_ground, alpha=dt), rates, angles, vel_water, vel_ground


def auv_step(
    state: AUVState,
    thrust: torch.Tensor,
    tau_yaw: torch.Tensor,
    tau_pitch: torch.Tensor,
    current: torch.Tensor,
    dt: float,
    cfg: AUVConfig,
) -> AUVState:
    """One semi-implicit Euler step of the REMUS-100-class model.

    thrust, tau_yaw, tau_pitch: [B, N] propeller thrust [N] and control torques [N·m] (already
    within actuator limits); current: [B, N, 3] water velocity at the vehicles [m/s].

    Decoupled surge, yaw and pitch subsystems (Prestero 2001; Fossen 2011, decoupled manoeuvring models):
        (m - X_u̇) u̇ = T - ½ρC_dA u|u|
        I_z r' = τ_ψ - d_r r                     r hard-limited to ±max_yaw_rate
        I_y q' = τ_θ - d_q q - W·BG·sinθ        q limited to ±max_pitch_rate, θ to ±max_pitch
    Damping and drag are taken implicitly (linearised at the old speed), so the step is stable for
    any dt; velocities are updated first and positions with the new velocities (symplectic Euler).
    Motion over ground = u·[cosθcosψ, cosθsinψ, sinθ] + current (Fossen 2011, §8.3: with an
    irrotational current the relative-velocity dynamics are unchanged).
    The arithmetic is `auv_substep`'s, on the three subsystems at once.
    """
    model = VehicleModel(cfg, dt, state.pos.device, state.pos.dtype)
    pos, rates, angles, vel_water, vel_ground = auv_substep(
        channels_first(state.pos, 1),
        state.packed_rates(),
        state.packed_angles(),
        torch.stack((thrust, tau_yaw, tau_pitch)),
        channels_first(current, 1),
        model,
    )
    return AUVState.from_packed(pos, rates, angles, vel_water, vel_ground)


def particle_step(
    state: AUVState,
    vel_cmd: torch.Tensor,
    current: torch.Tensor,
    dt: float,
    cfg: AUVConfig,
) -> AUVState:
    """One step of the paper's 3-D double integrator.

    vel_cmd: [B, N, 3] commanded velocity through the water; current: [B, N, 3].
    The acceleration drives the water velocity towards the command in one step where it can,
    limited in norm to max_accel_m_s2; the speed through the water is limited to max_speed_m_s.
    Yaw and pitch follow the velocity direction (kept when the vehicle is nearly stopped).
    """
    accel = accel_toward(state.vel_water, vel_cmd, dt, cfg)
    vel_water = state.vel_water + dt * accel
    speed = vel_water.norm(dim=-1, keepdim=True)
    vel_water = vel_water * (cfg.max_speed_m_s / speed.clamp_min(1e-9)).clamp(max=1.0)
    vel_ground = vel_water + current

    horizontal = vel_water[..., :2].norm(dim=-1)  # [B, N]
    moving = vel_water.norm(dim=-1) > 1e-3
    yaw = torch.where(horizontal > 1e-3, torch.atan2(vel_water[..., 1], vel_water[..., 0]), state.yaw)
    pitch = torch.where(moving, torch.atan2(vel_water[..., 2], horizontal), state.pitch)
    return AUVState(
        pos=state.pos + dt * vel_ground,
        yaw=yaw,
        pitch=pitch,
        surge=vel_water.norm(dim=-1),
        yaw_rate=wrap_angle(yaw - state.yaw) / dt,
        pitch_rate=(pitch - state.pitch) / dt,
        vel_water=vel_water,
        vel_ground=vel_ground,
    )


def accel_toward(vel: torch.Tensor, vel_cmd: torch.Tensor, dt: float, cfg: AUVConfig) -> torch.Tensor:
    """Particle acceleration `[B, N, 3]`: (vel_cmd - vel)/dt, its norm limited to max_accel_m_s2."""
    accel = (vel_cmd - vel) / dt
    norm = accel.norm(dim=-1, keepdim=True)
    return accel * (cfg.max_accel_m_s2 / norm.clamp_min(1e-9)).clamp(max=1.0)
