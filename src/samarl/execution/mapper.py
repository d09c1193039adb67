"""Action mapper (docs/environment.md: Execution): the policy's velocity command becomes autopilot setpoints.

a ∈ [-1, 1]³ is a velocity over ground in units of the max speed. With current compensation the
local current estimate is subtracted, giving the velocity the vehicle must hold through the water
(a current feed-forward: the vehicle crabs into the current). That water velocity, limited to the
max speed, is the particle's command; for the vehicle it becomes speed |v|, heading atan2(v_y, v_x)
and pitch atan2(v_z, |v_h|) within the pitch limit.
"""

from __future__ import annotations

import dataclasses
import math

import torch

from samarl.execution.config import ExecutionConfig
from samarl.tensorstate import TensorState
from samarl.world.auv import AUVState
from samarl.world.config import AUVConfig
from samarl.world.tensorops import channels_first, ge, lt, select

ACTION_DIM = 3  # an AUV's action: its commanded velocity over ground / v_max, (x, y, z) in [-1, 1]
_STILL_M_S = 1e-3  # below this horizontal command the heading setpoint keeps the current heading


@dataclasses.dataclass
class Setpoints(TensorState):
    speed: torch.Tensor  # [B, N] surge setpoint [m/s], >= 0
    heading: torch.Tensor  # [B, N] yaw setpoint [rad]
    pitch: torch.Tensor  # [B, N] pitch setpoint [rad]
    vel_cmd: torch.Tensor  # [B, N, 3] commanded velocity through the water [m/s]


def map_action(
    action: torch.Tensor,
    max_speed: float,
    current_estimate: torch.Tensor | None,
    state: AUVState,
    cfg: ExecutionConfig,
    auv_cfg: AUVConfig,
) -> Setpoints:
    """Setpoints from `action: [B, N, 3]` in [-1, 1]; `current_estimate: [B, N, 3]` or None."""
    vel = action.clamp(-1.0, 1.0) * max_speed  # [B, N, 3] over ground
    if cfg.current_compensation and current_estimate is not None:
        vel = vel - current_estimate
    vx, vy, vz = channels_first(vel, 1).contiguous()  # [B, N] each
    horizontal = torch.hypot(vx, vy)
    norm = torch.hypot(horizontal, vz)
    scale = (max_speed / norm.clamp_min(1e-9)).clamp_(max=1.0)
    vx, vy, vz, horizontal = vx * scale, vy * scale, vz * scale, horizontal * scale
    speed = norm * scale  # |vel|
    heading = select(lt(horizontal, _STILL_M_S), state.yaw, torch.atan2(vy, vx))
    max_pitch = math.radians(auv_cfg.max_pitch_deg)
    pitch = torch.atan2(vz, horizontal).clamp_(-max_pitch, max_pitch).mul_(ge(speed, _STILL_M_S))
    return Setpoints(speed=speed, heading=heading, pitch=pitch, vel_cmd=torch.stack((vx, vy, vz), dim=-1))
