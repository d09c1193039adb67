"""What an algorithm may know about an environment: its sizes, and the tensors of one step.

Algorithms depend on this module only, never on the simulator itself, so the same algorithm
code trains on the AUV tracking environment and on the PettingZoo/MPE2 validation task. Every
step has the generic fields (observations, state, reward, episode ends); what is the task's own
(SA-MARL's two rewards, scene labels, the network's topology) comes as named extras that the
environment declares in `EnvSpec.extras` and an algorithm declares it needs or reads.
"""

from __future__ import annotations

import dataclasses
import numbers
from typing import Any, Literal, Protocol, Sequence

import torch


@dataclasses.dataclass(frozen=True)
class Extra:
    """A named per-step tensor an environment may give beside the generic fields of `StepResult`.

    `shape` is per world, in agents (N) and fixed sizes: ("N",) is [B, N], ("N", "N") is [B, N, N].
    `kind` says how a transition holds it: "reward" is a part of the step's reward (read after the
    step, summed like the reward over an n-step window); "state" is a property of the state acted
    in (read before the step). `next` (state extras only): a transition also keeps the value at
    the next state, as it keeps next_obs.
    """

    shape: tuple[str | int, ...]
    dtype: torch.dtype
    kind: Literal["reward", "state"]
    next: bool
    doc: str

    def sizes(self, n_agents: int) -> tuple[int, ...]:
        return tuple(n_agents if d == "N" else int(d) for d in self.shape)


EXTRAS: dict[str, Extra] = {
    "reward_scene": Extra(
        ("N",), torch.float32, "reward", False, "SA-MARL's scene reward (docs/environment.md: Reward)"
    ),
    "reward_general": Extra(
        ("N",), torch.float32, "reward", False, "SA-MARL's general reward (docs/environment.md: Reward)"
    ),
    "scene": Extra(("N",), torch.long, "state", False, "scene label of each agent (docs/environment.md: Scenes)"),
    "topology": Extra(("N", "N"), torch.bool, "state", True, "agent i hears agent j this step (diagonal True)"),
    "reception": Extra(("N",), torch.bool, "state", True, "the cluster head received agent i's report this step"),
}
"""The extras an environment may declare in `EnvSpec.extras`. A new one is one entry here: the
replay buffer, the rollouts and the trainer handle every entry by its shape and kind."""


def reward_extras(names: Sequence[str]) -> tuple[str, ...]:
    """The names among `names` that are reward parts (kind "reward")."""
    return tuple(name for name in names if EXTRAS[name].kind == "reward")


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
    extras: tuple[str, ...] = ()
    """The names of `EXTRAS` this environment gives in every `StepResult.extras`."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "extras", tuple(self.extras))  # a list from run.json
        unknown = [name for name in self.extras if name not in EXTRAS]
        if unknown:
            raise ValueError(f"EnvSpec.extras: unknown {unknown}; allowed: {', '.join(EXTRAS)}")
        if (self.n_scenes > 0) != ("scene" in self.extras):
            raise ValueError(
                f"EnvSpec: n_scenes={self.n_scenes} with extras {list(self.extras)}: a task with scenes gives "
                "the 'scene' extra, and one without (n_scenes = 0) does not"
            )


def extras_for(spec: EnvSpec, needs: Sequence[str], reads: Sequence[str], who: str) -> tuple[str, ...]:
    """The extras an algorithm keeps: every one it `needs`, and those it `reads` that the
    environment gives. ValueError naming what is missing where the environment lacks a needed one."""
    missing = [name for name in needs if name not in spec.extras]
    if missing:
        offered = ", ".join(spec.extras) or "none"
        raise ValueError(
            f"{who} needs the environment's extras {', '.join(missing)} (StepResult.extras); this environment "
            f"gives: {offered}"
        )
    return tuple(needs) + tuple(name for name in reads if name in spec.extras and name not in needs)


@dataclasses.dataclass
class StepResult:
    """One batched step. Shapes: B environments, N agents, O obs, S state."""

    obs: torch.Tensor  # [B, N, O] float32, the observation to act on next
    state: torch.Tensor  # [B, S] global state for centralised critics
    reward: torch.Tensor  # [B, N] the total reward (the sum of the reward extras where there are any)
    terminated: torch.Tensor  # [B] bool
    truncated: torch.Tensor  # [B] bool
    # Auto-reset: the last obs / state of the episodes that ended this step. Read only in the rows
    # where `done`; other rows may hold anything. None when no episode ended.
    final_obs: torch.Tensor | None = None  # [B, N, O]
    final_state: torch.Tensor | None = None  # [B, S]
    # The task's named tensors, exactly the names of `spec.extras` (see `EXTRAS`), each
    # [B, *Extra.sizes(N)]; at an auto-reset, a state extra is the new episode's.
    extras: dict[str, torch.Tensor] = dataclasses.field(default_factory=dict)
    # info["reward_components"]: optional dict name -> [B, N] tensor (e.g. "track", "form"); the
    # trainer logs each one's episode sum, averaged over agents, beside the return.
    info: dict[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def done(self) -> torch.Tensor:
        return self.terminated | self.truncated

    @classmethod
    def from_fields(cls, fields: dict[str, Any]) -> StepResult:
        """A result from its fields by name, as a checkpoint holds them; a checkpoint written
        before the extras were named held them as fields of their own, and they go to `extras`."""
        own = {f.name for f in dataclasses.fields(cls)}
        extras = dict(fields.get("extras") or {})
        extras.update({k: v for k, v in fields.items() if k in EXTRAS and k not in own})
        return cls(**{k: v for k, v in fields.items() if k in own and k != "extras"}, extras=extras)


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
