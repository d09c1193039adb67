"""Every per-world tensor of the tracking environment, in one `EnvState`, and the layout of the
global state vector the centralised critics read.

`TrackingEnv.worlds` is an EnvState with the batch of B worlds first in every tensor; a reset
draws a fresh EnvState for the worlds it restarts and writes it in with `assign_`, a checkpoint is
`as_dict()`, moving to a device is `to()`. The network's and the metrics' states are their own
(`env.network.state`, `env.metrics.state`).
"""

from __future__ import annotations

import dataclasses

import torch

from samarl.execution.autopilot import AutopilotState
from samarl.perception.ego import EgoEstimate
from samarl.perception.tracker import TrackState
from samarl.tensorstate import TensorState
from samarl.world.auv import AUVState
from samarl.world.currents import OceanCurrent
from samarl.world.obstacles import Obstacles
from samarl.world.targets import TargetState
from samarl.world.terrain import Terrain


@dataclasses.dataclass
class EnvState(TensorState):
    """B worlds of N AUVs, M targets and K obstacle slots."""

    # The world as it is.
    terrain: Terrain
    obstacles: Obstacles
    current: OceanCurrent
    auv: AUVState
    targets: TargetState
    pid: AutopilotState  # the AUVs' autopilots
    alive: torch.Tensor  # [B, N] bool: not failed
    # What the AUVs know.
    ego: EgoEstimate  # their estimates of their own motion
    track: TrackState  # the tracking filter of each AUV's assigned target
    hint: torch.Tensor  # [B, M, 3] the USV's coarse fix of every target, sent in Glo_Request
    # The task: the heads' Local_task decision, and what each AUV acts on once it has heard it.
    task_target: torch.Tensor  # [B, N] long
    task_slot: torch.Tensor  # [B, N] long
    task_group: torch.Tensor  # [B, N] long: AUVs sharing the target
    task_phase: torch.Tensor  # [B, M] the heads' ring phase per target
    assignment: torch.Tensor  # [B, N] long: the target each AUV acts on
    ring_slot: torch.Tensor  # [B, N] long
    ring_group: torch.Tensor  # [B, N] long
    ring_phase: torch.Tensor  # [B, N]
    # The last step, for the reward's smoothness terms and the next Loc_Reply.
    prev_vel: torch.Tensor  # [B, N, 3]
    last_action: torch.Tensor  # [B, N, 3]
    last_reward: torch.Tensor  # [B, N] Instant_reward of the next Loc_Reply
    last_flags: torch.Tensor  # [B, N] int32: its Error_flag
    step_count: torch.Tensor  # [B] long


# The fields the environment's state_dict held at the top level before EnvState (checkpoints of
# earlier versions load through `from_flat`).
FLAT_FIELDS = tuple(f.name for f in dataclasses.fields(EnvState))


def from_flat(template: EnvState, saved: dict) -> EnvState:
    """An EnvState from a checkpoint of the earlier layout, whose fields were top-level keys."""
    return template.from_dict({name: saved[name] for name in FLAT_FIELDS})


def state_layout(n_agents: int, n_targets: int, n_obstacles: int) -> tuple[tuple[str, int], ...]:
    """The segments of the global state vector [B, S], in order, with their sizes:
    per AUV position (3), velocity over ground (3), cos yaw, sin yaw, pitch, alive and its
    assignment one-hot (M); per target position and velocity (6); per obstacle slot centre (3),
    radius, shape and whether it is there (6); the topology (N x N); the episode's elapsed share."""
    n, m, k = n_agents, n_targets, n_obstacles
    return (("auvs", n * (10 + m)), ("targets", 6 * m), ("obstacles", 6 * k), ("topology", n * n), ("time", 1))
