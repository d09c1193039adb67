"""What every algorithm class has in common: construction from (spec, config, device, seed),
its own random generator, an update counter, and checkpointing by attribute name.

`OffPolicyAlgorithm` adds the replay buffer: `record` stores transitions, `ready` says when
there is a batch to learn from, `sample` draws one with the algorithm's generator.

A subclass lists in `checkpointed` the attributes (modules, optimisers, normalisers: anything
with state_dict / load_state_dict) that a checkpoint must hold; `state_dict` adds the
generator state, the counters and the replay buffer.
"""

from __future__ import annotations

import contextlib
import copy
from typing import Any, ClassVar, Iterable, Iterator

import torch
from torch import nn

from samarl.algos.core.config import OffPolicyConfig
from samarl.algos.core.replay import ReplayBuffer, TransitionBatch
from samarl.algos.core.seeding import derive_seed, make_generator
from samarl.configbase import StrictModel
from samarl.env.spec import EnvSpec, StepResult, usable_device


class AlgorithmBase:
    name: ClassVar[str]
    config_class: ClassVar[type[StrictModel]]
    checkpointed: ClassVar[tuple[str, ...]] = ()

    def __init__(self, spec: EnvSpec, config: StrictModel, *, device: torch.device | str = "cpu", seed: int = 0) -> None:
        self.spec, self.config, self.device, self.seed = spec, config, usable_device(device), seed
        # Exploration noise and minibatch draws; network initialisation uses `init_seed`.
        self.generator = make_generator(derive_seed(seed, 1), self.device)
        self.init_seed = derive_seed(seed, 0)
        self.updates = 0  # learning steps done

    def state_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "config": self.config.model_dump(mode="json"),
            # Copies: an optimiser's state_dict shares its tensors (Adam's step counter), so an
            # in-memory round trip would otherwise couple the two optimisers.
            "modules": {attr: copy.deepcopy(getattr(self, attr).state_dict()) for attr in self.checkpointed},
            "generator": self.generator.get_state(),
            "updates": self.updates,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if state["name"] != self.name:
            raise ValueError(f"checkpoint of {state['name']!r} cannot be loaded into {self.name!r}")
        for attr in self.checkpointed:
            getattr(self, attr).load_state_dict(copy.deepcopy(state["modules"][attr]))
        self.generator.set_state(state["generator"])
        self.updates = int(state["updates"])


class OffPolicyAlgorithm(AlgorithmBase):
    config: OffPolicyConfig

    def __init__(self, spec: EnvSpec, config: OffPolicyConfig, *, device: torch.device | str = "cpu", seed: int = 0) -> None:
        super().__init__(spec, config, device=device, seed=seed)
        self.buffer = ReplayBuffer(spec, config.buffer_size, self.device)

    def record(self, before: StepResult, actions: torch.Tensor, after: StepResult) -> None:
        self.buffer.add(before, actions, after)

    def ready(self) -> bool:
        return len(self.buffer) >= self.config.batch_size

    def sample(self) -> TransitionBatch:
        return self.buffer.sample(self.config.batch_size, self.generator)

    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "replay": self.buffer.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        self.buffer.load_state_dict(state["replay"])


def optimizer_step(
    optimizer: torch.optim.Optimizer, loss: torch.Tensor, params: Iterable[nn.Parameter], max_grad_norm: float | None
) -> float:
    """zero_grad, backward, clip the gradient norm (if set), step. Returns the norm before clipping
    (NaN when clipping is off, to avoid computing it)."""
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    norm = float("nan")
    if max_grad_norm is not None:
        norm = float(nn.utils.clip_grad_norm_(list(params), max_grad_norm))
    optimizer.step()
    return norm


@contextlib.contextmanager
def frozen(module: nn.Module) -> Iterator[None]:
    """Parameters of `module` need no gradient inside the block (the critic during an actor
    loss: gradients flow through it to the actions, not into its weights)."""
    flags = [p.requires_grad for p in module.parameters()]
    module.requires_grad_(False)
    try:
        yield
    finally:
        for p, flag in zip(module.parameters(), flags):
            p.requires_grad_(flag)
