"""What an algorithm may know about an environment: its sizes, and the tensors of one step.

Algorithms depend on this module only, never on the simulator itself, so the same algorithm
code trains on the AUV tracking environment and on the PettingZoo/MPE2 validation task.
"""

from __future__ import annotations

import dataclasses
import numbers
from typing import Any, Protocol

import torch


@dataclasses.dataclass(frozen=True)
class EnvSpec:
    n_agents: int
    obs_dim: int
    state_dim: int
    act_dim: int
    n_scenes: int
    """Number of scene labels (4 for the tracking task, docs/environment.md: Scenes); 0 when the task has none."""
    episode_limit: int
    """Steps until truncation."""


@dataclasses.dataclass
class StepResult:
    """One batched step. Shapes: B environments, N agents, O obs, S state, C components."""

    obs: torch.Tensor  # [B, N, O] float32, the observation to act on next
    state: torch.Tensor  # [B, S] global state for centralised critics
    reward: torch.Tensor  # [B, N] total reward = reward_scene + reward_general
    reward_scene: torch.Tensor  # [B, N] SA-MARL scene reward (docs/environment.md: Reward)
    reward_general: torch.Tensor  # [B, N] SA-MARL general reward (docs/environment.md: Reward)
    scene: torch.Tensor  # [B, N] long scene label (docs/environment.md: Scenes), -1 where the task has none
    terminated: torch.Tensor  # [B] bool
    truncated: torch.Tensor  # [B] bool
    topology: torch.Tensor  # [B, N, N] bool, i hears j this step (diagonal True)
    reception: torch.Tensor  # [B, N] bool, the cluster head received agent i's report this step
    # Auto-reset: the last obs / state of the episodes that ended this step. Read only in the rows
    # where `done`; other rows may hold anything. None when no episode ended.
    final_obs: torch.Tensor | None = None  # [B, N, O]
    final_state: torch.Tensor | None = None  # [B, S]
    # info["reward_components"]: optional dict name -> [B, N] tensor (e.g. "track", "form"); the
    # trainer logs each one's episode sum, averaged over agents, beside the return.
    info: dict[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def done(self) -> torch.Tensor:
        return self.terminated | self.truncated


class BatchedMultiAgentEnv(Protocol):
    """The contract between environments and algorithms.

    `step` with auto-reset enabled resets every environment whose episode ended: `obs` and `state`
    are then the first ones of the new episode, `final_obs` / `final_state` the last ones of the old.

    An environment that also has `state_dict()` / `load_state_dict(state)` (the simulator's state
    and generators) lets the trainer resume a checkpointed run mid-episode exactly.
    """

    spec: EnvSpec
    num_envs: int
    device: torch.device

    def reset(self, seed: int | None = None) -> StepResult: ...

    def step(self, actions: torch.Tensor) -> StepResult: ...


def as_actions(actions, num_envs: int, spec: EnvSpec, device: torch.device | str = "cpu") -> torch.Tensor:
    """`actions` as a float32 tensor [num_envs, spec.n_agents, spec.act_dim] on `device`; ValueError
    naming the shape expected, or the non-finite values, otherwise."""
    actions = torch.as_tensor(actions, dtype=torch.float32, device=device)
    expected = (num_envs, spec.n_agents, spec.act_dim)
    if tuple(actions.shape) != expected:
        raise ValueError(
            f"actions must have shape {expected} (envs, agents, {spec.act_dim}), got {tuple(actions.shape)}"
        )
    if not torch.isfinite(actions).all():
        raise ValueError("actions contain NaN or inf")
    return actions


def batch_size(num_envs: Any) -> int:
    """`num_envs` as an int, or a ValueError naming it when it is not a whole number of at least 1
    (a bool is not; a numpy integer is)."""
    if isinstance(num_envs, bool) or not isinstance(num_envs, numbers.Integral) or num_envs < 1:
        raise ValueError(f"num_envs={num_envs!r} must be a whole number of at least 1")
    return int(num_envs)


def usable_device(device: torch.device | str) -> torch.device:
    """`device` as a `torch.device`, or a ValueError saying why it cannot be used here: a CUDA
    device with a torch build or machine that has none (a CPU-only build cannot even seed a CUDA
    generator), or a CUDA index beyond the devices present."""
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as exc:
        raise ValueError(f"device={device!r} is not a torch device ({exc}); use 'cpu' or 'cuda'") from None
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(
                f"device={device!r}: torch {torch.__version__} sees no CUDA device (torch.cuda.is_available() is "
                "False); use device='cpu', or install a CUDA build of torch (README, 'PyTorch')"
            )
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise ValueError(
                f"device={device!r}: there are {torch.cuda.device_count()} CUDA devices (0 to "
                f"{torch.cuda.device_count() - 1})"
            )
    return dev
