"""PID autopilot (docs/environment.md: Execution): speed, heading and pitch loops with feed-forward and anti-windup.

Three decoupled loops in the usual form for a torpedo-shaped AUV (Fossen 2011, ch. 12, PID
autopilots):

    thrust = ½ρC_dA·u_d|u_d|             + k_p e_u + k_i ∫e_u          speed PI + drag feed-forward
    τ_ψ    =                               k_p e_ψ + k_i ∫e_ψ − k_d r    heading PD, e_ψ wrapped
    τ_θ    = W·BG·sin θ_d                 + k_p e_θ + k_i ∫e_θ − k_d q    pitch PID + restoring feed-forward

The derivative acts on the measured rate (r, q) rather than on the error, so a setpoint change at
a policy step gives no derivative kick. Each integral state holds k_i∫e in output units, limited
to ±`integral_limit`, and stops integrating while the output is saturated in the direction the
error pushes (conditional integration; Åström & Hägglund 2006, on integrator windup). Outputs are clipped to the
actuator limits; an unclipped demand at or above `saturation_fraction` of a limit raises its bit.
"""

from __future__ import annotations

import dataclasses

import torch

from samarl.execution.config import ExecutionConfig
from samarl.execution.flags import ErrorFlag
from samarl.execution.mapper import Setpoints
from samarl.tensorstate import TensorState
from samarl.world.auv import AUVState, drag_factor, restoring_moment_factor
from samarl.world.config import AUVConfig
from samarl.world.tensorops import ge, gt, select, wrap_angle_


@dataclasses.dataclass
class AutopilotState(TensorState):
    """Integral terms k_i∫e of the three loops, in output units."""

    speed_integral: torch.Tensor  # [B, N] [N]
    heading_integral: torch.Tensor  # [B, N] [N·m]
    pitch_integral: torch.Tensor  # [B, N] [N·m]

    @classmethod
    def zeros(cls, num_envs: int, n_agents: int, device: torch.device | str) -> "AutopilotState":
        z = torch.zeros(num_envs, n_agents, device=device)
        return cls(speed_integral=z.clone(), heading_integral=z.clone(), pitch_integral=z.clone())

    def packed(self) -> torch.Tensor:
        """[3, B, N]: the speed, heading and pitch integrals (the packed form of `autopilot_substep`)."""
        return torch.stack((self.speed_integral, self.heading_integral, self.pitch_integral))

    @classmethod
    def from_packed(cls, integral: torch.Tensor) -> "AutopilotState":
        return cls(speed_integral=integral[0], heading_integral=integral[1], pitch_integral=integral[2])


class AutopilotGains:
    """The three loops' gains and limits for a substep `dt`, as [3, 1, 1] tensors over the
    (speed, heading, pitch) channels, computed once per configuration."""

    def __init__(
        self,
        cfg: ExecutionConfig,
        auv_cfg: AUVConfig,
        dt: float,
        device: torch.device | str,
        dtype: torch.dtype = torch.float32,
    ):
        loops = (cfg.speed_pid, cfg.heading_pid, cfg.pitch_pid)
        channels = lambda *v: torch.tensor(v, dtype=dtype, device=device).view(3, 1, 1)  # noqa: E731
        self.kp = channels(*(g.kp for g in loops))
        # The derivative acts on the measured rates (r, q); the speed loop is PI.
        self.neg_kd = channels(0.0, -cfg.heading_pid.kd, -cfg.pitch_pid.kd)
        self.ki_dt = channels(*(g.ki * dt for g in loops))
        self.integral_limit = channels(*(g.integral_limit for g in loops))
        self.neg_integral_limit = -self.integral_limit
        limits = (auv_cfg.max_thrust_n, auv_cfg.max_yaw_torque_n_m, auv_cfg.max_pitch_torque_n_m)
        self.limit = channels(*limits)
        self.neg_limit = -self.limit
        self.saturation = channels(*(cfg.saturation_fraction * x for x in limits))
        self.flag_bits = channels(
            float(ErrorFlag.THRUST_SATURATED), float(ErrorFlag.YAW_SATURATED), float(ErrorFlag.PITCH_SATURATED)
        )
        self.drag = drag_factor(auv_cfg)
        self.restoring = restoring_moment_factor(auv_cfg)

    def feed_forward(self, setpoints: Setpoints) -> tuple[torch.Tensor, torch.Tensor]:
        """(target [3, B, N] = u_d, psi_d, theta_d; feed-forward [3, B, N] = drag at u_d, 0,
        restoring moment at theta_d): what stays fixed over the substeps of one policy step."""
        u_d = setpoints.speed
        target = torch.stack((u_d, setpoints.heading, setpoints.pitch))
        ff = torch.stack((self.drag * u_d * u_d.abs(), torch.zeros_like(u_d), self.restoring * setpoints.pitch.sin()))
        return target, ff

    def saturation_bits(self, peak_demand: torch.Tensor) -> torch.Tensor:
        """int32 [B, N] ErrorFlag bits of the loops whose unclipped |demand| ([3, B, N]) reached
        `saturation_fraction` of their limit."""
        return (ge(peak_demand, self.saturation) * self.flag_bits).sum(0).to(torch.int32)


def autopilot_substep(
    target: torch.Tensor,
    feed_forward: torch.Tensor,
    rates: torch.Tensor,
    angles: torch.Tensor,
    integral: torch.Tensor,
    gains: AutopilotGains,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The three loops at once on packed tensors (see `AutopilotGains.feed_forward`, `AUVState.packed_rates`):
    returns (clipped output [3, B, N] = thrust, tau_yaw, tau_pitch; new integral [3, B, N];
    unclipped |demand| [3, B, N])."""
    error = target - torch.cat((rates[:1], angles))  # e_u, e_psi, e_theta
    wrap_angle_(error[1])
    without_integral = torch.addcmul(torch.addcmul(feed_forward, gains.kp, error), gains.neg_kd, rates)
    candidate = torch.addcmul(integral, gains.ki_dt, error)
    candidate = torch.minimum(torch.maximum(candidate, gains.neg_integral_limit), gains.integral_limit)
    demand = without_integral + candidate
    # Conditional integration: hold the integral while the output is beyond its limit in the
    # direction the error pushes.
    winding_up = gt(demand.abs(), gains.limit) * gt(error * demand, 0.0)
    integral = select(winding_up, integral, candidate)
    demand = without_integral + integral
    output = torch.minimum(torch.maximum(demand, gains.neg_limit), gains.limit)
    return output, integral, demand.abs()


def autopilot_control(
    setpoints: Setpoints,
    state: AUVState,
    pid_state: AutopilotState,
    dt: float,
    cfg: ExecutionConfig,
    auv_cfg: AUVConfig,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, AutopilotState]:
    """(thrust [B, N], tau_yaw [B, N], tau_pitch [B, N], saturated bits int32 [B, N], new state).

    One substep of the three loops; the arithmetic is `autopilot_substep`'s.
    """
    gains = AutopilotGains(cfg, auv_cfg, dt, state.pos.device, state.pos.dtype)
    target, ff = gains.feed_forward(setpoints)
    output, integral, demand = autopilot_substep(
        target, ff, state.packed_rates(), state.packed_angles(), pid_state.packed(), gains
    )
    return output[0], output[1], output[2], gains.saturation_bits(demand), AutopilotState.from_packed(integral)
