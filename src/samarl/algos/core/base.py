"""What every algorithm class has in common: construction from (spec, config, device, seed),
its own random generator, an update counter, and checkpointing by attribute name.

`OffPolicyAlgorithm` adds the replay buffer: `record` stores transitions (n-step ones with
`n_step` > 1, through `NStepWindow`), `ready` says when there is a batch to learn from, `sample`
draws one with the algorithm's generator, `bootstrap_discount` is the factor of the target's
bootstrapped value. With `normalize_inputs` it keeps running statistics of observations and
state (`RunningMeanStd`), updated by `record`, applied by `actor_obs` when acting and by
`normalized` to each sampled batch (the buffer holds raw inputs, so every batch is normalised
with the current statistics, as FastTD3 does).

A subclass lists in `checkpointed` the attributes (modules, optimisers, normalisers: anything
with state_dict / load_state_dict) that a checkpoint must hold; `state_dict` adds the
generator state, the counters and the replay buffer.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
from typing import Any, ClassVar, Iterable, Iterator

import torch
from torch import nn

from samarl.algos.core.config import OffPolicyConfig
from samarl.algos.core.exploration import ActionNoise
from samarl.algos.core.normalization import RunningMeanStd
from samarl.algos.core.replay import NStepWindow, ReplayBuffer, TransitionBatch, transition_fields
from samarl.algos.core.seeding import derive_seed, make_generator
from samarl.configbase import StrictModel
from samarl.env.spec import EnvSpec, StepResult, extras_for, usable_device


class AlgorithmBase:
    name: ClassVar[str]
    config_class: ClassVar[type[StrictModel]]
    checkpointed: ClassVar[tuple[str, ...]] = ()
    checkpoint_optional: ClassVar[tuple[str, ...]] = ()
    """Entries of `checkpointed` that checkpoints of an earlier version may lack (they load as built)."""
    needs_extras: ClassVar[tuple[str, ...]] = ()
    """The environment's extras (`samarl.env.spec.EXTRAS`) this algorithm cannot learn without."""
    reads_extras: ClassVar[tuple[str, ...]] = ()
    """Extras it uses where the environment gives them (the topology: full communication without)."""
    default_num_envs: ClassVar[int] = 16
    """Worlds a training run steps together when it is not told: the count its defaults were chosen
    at (the off-policy algorithms' tuning, docs/tuning.md; the on-policy core's, docs/learning.md)."""

    def __init__(
        self, spec: EnvSpec, config: StrictModel, *, device: torch.device | str = "cpu", seed: int = 0
    ) -> None:
        self.spec, self.config, self.device, self.seed = spec, config, usable_device(device), seed
        self.extras = extras_for(spec, self.needs_extras, self.reads_extras, self.name)  # the extras it keeps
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
        for attr in self.saved_modules(state):
            getattr(self, attr).load_state_dict(copy.deepcopy(state["modules"][attr]))
        self.generator.set_state(state["generator"])
        self.updates = int(state["updates"])

    def saved_modules(self, state: dict[str, Any]) -> list[str]:
        """The `checkpointed` entries a checkpoint's state holds, or must hold (the optional ones it lacks are left out)."""
        return [a for a in self.checkpointed if a in state["modules"] or a not in self.checkpoint_optional]

    def restart_episodes(self) -> None:
        """The worlds were reset outside an episode end (a new run on this algorithm): forget
        whatever spans steps (the n-step window). Nothing to forget here."""


class OffPolicyAlgorithm(AlgorithmBase):
    config: OffPolicyConfig

    def __init__(
        self, spec: EnvSpec, config: OffPolicyConfig, *, device: torch.device | str = "cpu", seed: int = 0
    ) -> None:
        super().__init__(spec, config, device=device, seed=seed)
        self.buffer = ReplayBuffer(spec, config.buffer_size, self.device, self.extras)
        self.window = NStepWindow(config.n_step, config.gamma, self.extras) if config.n_step > 1 else None
        self.input_norm = (
            nn.ModuleDict({"obs": RunningMeanStd(spec.obs_dim), "state": RunningMeanStd(spec.state_dim)}).to(
                self.device
            )
            if config.normalize_inputs
            else None
        )
        self.action_noise = ActionNoise(config.noise_color, spec.episode_limit, self.generator, self.device)

    def actor_obs(self, obs: torch.Tensor) -> torch.Tensor:
        """obs [B, N, O] as the networks see it: normalised with `normalize_inputs`, else as is."""
        return obs if self.input_norm is None else self.input_norm["obs"].normalize(obs)

    def exploration_eps(self, obs: torch.Tensor) -> torch.Tensor | None:
        """The coloured noise eps [B, N, A] for a stochastic actor's sample at obs [B, N, O], or
        None with white noise (`noise_color` 0): the actor then draws it from the generator."""
        if self.config.noise_color == 0.0:
            return None
        return self.action_noise.sample((*obs.shape[:2], self.spec.act_dim))

    def normalized(self, batch: TransitionBatch) -> TransitionBatch:
        """The batch's observations and states normalised with the current statistics."""
        if self.input_norm is None:
            return batch
        obs, state = self.input_norm["obs"].normalize, self.input_norm["state"].normalize
        return dataclasses.replace(
            batch,
            obs=obs(batch.obs),
            next_obs=obs(batch.next_obs),
            state=state(batch.state),
            next_state=state(batch.next_state),
        )

    def record(self, before: StepResult, actions: torch.Tensor, after: StepResult) -> None:
        if self.input_norm is not None:
            self.input_norm["obs"].update(before.obs.to(self.device))
            self.input_norm["state"].update(before.state.to(self.device))
        self.action_noise.episodes_ended(after.done)
        if self.window is None:
            self.buffer.add(before, actions, after)
            return
        fields = self.window.push(transition_fields(before, actions, after, self.extras))
        if fields is not None:
            self.buffer.add_fields(fields)

    def restart_episodes(self) -> None:
        self.action_noise.restart()
        if self.window is not None:
            self.window.clear()

    def bootstrap_discount(self, batch: TransitionBatch) -> torch.Tensor:
        """gamma^m (1 - terminated) [b, 1], m = the rewards a row sums (1 unless n-step): the factor
        of the bootstrapped value in every off-policy target, y = r + gamma^m (1 - d) V(s')."""
        return (self.config.gamma ** batch.steps.to(torch.float32) * (~batch.terminated).float())[:, None]

    def ready(self) -> bool:
        return len(self.buffer) >= self.config.batch_size

    def sample(self) -> TransitionBatch:
        return self.normalized(self.buffer.sample(self.config.batch_size, self.generator))

    def state_dict(self) -> dict[str, Any]:
        out = {**super().state_dict(), "replay": self.buffer.state_dict()}
        if self.window is not None:
            out["n_step_window"] = self.window.state_dict()
        if self.input_norm is not None:
            out["input_norm"] = copy.deepcopy(self.input_norm.state_dict())
        if self.config.noise_color > 0.0:
            out["action_noise"] = self.action_noise.state_dict()
        return out

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        self.buffer.load_state_dict(state["replay"])
        if self.window is not None:
            self.window.load_state_dict(state["n_step_window"], self.device)
        if self.input_norm is not None:
            self.input_norm.load_state_dict(copy.deepcopy(state["input_norm"]))
        if self.config.noise_color > 0.0:
            self.action_noise.load_state_dict(state["action_noise"])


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
