"""The one interface every algorithm implements, so experiments never know which one they run.

The training loop (samarl.algos.core.trainer) drives any algorithm the same way:

    actions = algo.act(result.obs, result.state, deterministic=False)
    next_result = env.step(actions)
    algo.record(result, actions, next_result)
    if algo.ready():
        metrics = algo.update()

`act(..., deterministic=True)` is the evaluation policy. `state_dict` holds everything needed to
resume training (models, optimisers, normalisers, counters, buffers where the algorithm says so).

An algorithm that steps environments of its own (MA-A3C's asynchronous worker processes) also
implements `SelfCollecting`; the trainer then calls `collect` instead of stepping its environment,
and counts the environment steps the algorithm reports toward the same budget.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Protocol, runtime_checkable

import torch

from samarl.env.spec import BatchedMultiAgentEnv, EnvSpec, StepResult


@runtime_checkable
class Algorithm(Protocol):
    name: str
    spec: EnvSpec

    def act(self, obs: torch.Tensor, state: torch.Tensor | None, *, deterministic: bool) -> torch.Tensor:
        """obs [B, N, O], state [B, S] -> actions [B, N, A] in [-1, 1]."""
        ...

    def record(self, before: StepResult, actions: torch.Tensor, after: StepResult) -> None:
        """Store one batched transition (replay buffer, rollout, ...)."""
        ...

    def ready(self) -> bool:
        """True when `update` should be called now."""
        ...

    def update(self) -> dict[str, float]:
        """One learning step (or one epoch for on-policy methods); returns scalar metrics."""
        ...

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...


@dataclasses.dataclass
class Collected:
    """What one `SelfCollecting.collect` call did."""

    env_steps: int  # transitions stepped, summed over all the algorithm's environments
    updates: int  # learning steps applied
    episodes: list[dict[str, Any]]  # the episodes that ended, as `trainer.EpisodeTracker` records them
    metrics: dict[str, float]  # scalar update metrics, averaged over the call


@runtime_checkable
class SelfCollecting(Protocol):
    """An algorithm whose own processes step their own environments (MA-A3C)."""

    def collect(self, env: BatchedMultiAgentEnv | None, max_env_steps: int) -> Collected:
        """Collect about `max_env_steps` transitions (never fewer; possibly one segment more) and
        learn from them. `env` is the trainer's environment, a template for the algorithm's own
        environments where it has no factory of its own."""
        ...


@runtime_checkable
class Scheduled(Protocol):
    """An algorithm whose settings follow the run's progress (PPO's annealed learning rate)."""

    def set_progress(self, fraction: float) -> None:
        """`fraction` of the trainer's environment-step budget is done, in [0, 1]."""
        ...
