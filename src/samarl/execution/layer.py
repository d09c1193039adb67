"""The execution network layer: one policy step of action → setpoints → PID → dynamics, in substeps."""

from __future__ import annotations

import dataclasses
from typing import Callable, NamedTuple

import torch

from samarl.execution.autopilot import AutopilotGains, AutopilotState, autopilot_substep
from samarl.execution.config import ExecutionConfig
from samarl.execution.flags import ErrorFlag, raise_flag
from samarl.execution.mapper import Setpoints, map_action
from samarl.world.auv import AUVState, VehicleModel, accel_toward, auv_substep, particle_step
from samarl.world.config import AUVConfig
from samarl.world.tensorops import channels_first, channels_last

CurrentFn = Callable[[torch.Tensor], torch.Tensor]
"""Water velocity `[B, N, 3]` at the positions `[B, N, 3]`."""


@dataclasses.dataclass
class Actuation:
    """What the actuators did over the policy step, averaged over the substeps; all `[B, N]`.

    In `particle` dynamics the thrust is the force m·|a| the point mass needed and the torques are 0.
    """

    mean_thrust_n: torch.Tensor
    mean_abs_yaw_torque_n_m: torch.Tensor
    mean_abs_pitch_torque_n_m: torch.Tensor
    setpoints: Setpoints


class ExecutionStep(NamedTuple):
    state: AUVState
    pid: AutopilotState
    flags: torch.Tensor  # [B, N] int32, saturation bits of ErrorFlag raised in any substep
    actuation: Actuation


class ExecutionLayer:
    """Runs `cfg.substeps` substeps of the chosen dynamics per policy step."""

    def __init__(self, cfg: ExecutionConfig, auv_cfg: AUVConfig) -> None:
        self.cfg = cfg
        self.auv_cfg = auv_cfg
        self._constants: dict[tuple, tuple[VehicleModel, AutopilotGains]] = {}

    def _model(self, dt: float, like: torch.Tensor) -> tuple[VehicleModel, AutopilotGains]:
        """The vehicle's and the autopilot's constants for a substep `dt`, built once per device."""
        key = (dt, like.device, like.dtype)
        if key not in self._constants:
            self._constants[key] = (
                VehicleModel(self.auv_cfg, dt, like.device, like.dtype),
                AutopilotGains(self.cfg, self.auv_cfg, dt, like.device, like.dtype),
            )
        return self._constants[key]

    def step(
        self,
        state: AUVState,
        pid: AutopilotState,
        action: torch.Tensor,
        current_fn: CurrentFn,
        current_estimate: torch.Tensor | None,
        dt_policy: float,
    ) -> ExecutionStep:
        """Advance by `dt_policy` under `action: [B, N, 3]` in [-1, 1].

        The setpoints are computed once from the action and the vehicle's `current_estimate:
        [B, N, 3]` (None: no compensation); the true current is `current_fn` at the vehicle's
        position, sampled every substep.
        """
        cfg, auv_cfg = self.cfg, self.auv_cfg
        setpoints = map_action(action, auv_cfg.max_speed_m_s, current_estimate, state, cfg, auv_cfg)
        dt = dt_policy / cfg.substeps
        if auv_cfg.dynamics == "particle":
            return self._particle(state, pid, setpoints, current_fn, dt)
        model, gains = self._model(dt, state.pos)
        target, feed_forward = gains.feed_forward(setpoints)
        # The three loops and the three subsystems advance together, packed channel-first.
        pos, rates, angles, integral = state.pos, state.packed_rates(), state.packed_angles(), pid.packed()
        pos = channels_first(pos, 1).contiguous()  # [3, B, N]
        vel_water, vel_ground = channels_first(state.vel_water, 1), channels_first(state.vel_ground, 1)
        drives, demands = [], []
        for _ in range(cfg.substeps):
            current = channels_first(current_fn(channels_last(pos, 1)), 1)
            drive, integral, demand = autopilot_substep(target, feed_forward, rates, angles, integral, gains)
            pos, rates, angles, vel_water, vel_ground = auv_substep(pos, rates, angles, drive, current, model)
            drives.append(drive)
            demands.append(demand)
        drive = torch.stack(drives)  # [S, 3, B, N]: thrust, tau_yaw, tau_pitch per substep
        mean = drive.mean(0)
        mean_abs = drive.abs().mean(0)
        actuation = Actuation(
            mean_thrust_n=mean[0],
            mean_abs_yaw_torque_n_m=mean_abs[1],
            mean_abs_pitch_torque_n_m=mean_abs[2],
            setpoints=setpoints,
        )
        return ExecutionStep(
            state=AUVState.from_packed(pos, rates, angles, vel_water, vel_ground),
            pid=AutopilotState.from_packed(integral),
            flags=gains.saturation_bits(torch.stack(demands).amax(0)),
            actuation=actuation,
        )

    def _particle(
        self, state: AUVState, pid: AutopilotState, setpoints: Setpoints, current_fn: CurrentFn, dt: float
    ) -> ExecutionStep:
        cfg, auv_cfg = self.cfg, self.auv_cfg
        flags = torch.zeros(state.surge.shape, dtype=torch.int32, device=state.surge.device)
        thrust_sum = torch.zeros_like(state.surge)
        for _ in range(cfg.substeps):
            current = current_fn(state.pos)
            accel = accel_toward(state.vel_water, setpoints.vel_cmd, dt, auv_cfg)
            demand = (setpoints.vel_cmd - state.vel_water).norm(dim=-1) / dt
            flags = raise_flag(
                flags, ErrorFlag.THRUST_SATURATED, demand >= cfg.saturation_fraction * auv_cfg.max_accel_m_s2
            )
            thrust_sum = thrust_sum + auv_cfg.mass_kg * accel.norm(dim=-1)
            state = particle_step(state, setpoints.vel_cmd, current, dt, auv_cfg)
        zeros = torch.zeros_like(thrust_sum)
        actuation = Actuation(
            mean_thrust_n=thrust_sum / float(cfg.substeps),
            mean_abs_yaw_torque_n_m=zeros,
            mean_abs_pitch_torque_n_m=zeros.clone(),
            setpoints=setpoints,
        )
        return ExecutionStep(state=state, pid=pid, flags=flags, actuation=actuation)
