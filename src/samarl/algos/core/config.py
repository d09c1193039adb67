"""Algorithm hyperparameters as data: one TOML file per algorithm in `samarl/algos/configs/`,
validated into the pydantic config class that sits next to the algorithm.

    defaults of the config class  <-  configs/<name>.toml  <-  overrides (nested or dotted)

A wrong key or value fails here, with the field, the value and what is allowed.
"""

from __future__ import annotations

import tomllib
from importlib import resources
from typing import Any, Mapping, TypeVar

from pydantic import Field, ValidationError

from samarl.configbase import StrictModel
from samarl.env.config import ConfigError, deep_merge, dotted_to_nested

C = TypeVar("C", bound=StrictModel)


def read_algorithm_toml(name: str) -> dict[str, Any]:
    path = resources.files("samarl.algos").joinpath("configs").joinpath(f"{name}.toml")
    try:
        return tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"no hyperparameter file configs/{name}.toml for algorithm {name!r}") from None


def load_algorithm_config(name: str, config_class: type[C], overrides: Mapping[str, Any] | None = None) -> C:
    """The validated config of algorithm `name`: its TOML file plus `overrides`."""
    data = read_algorithm_toml(name)
    if overrides:
        data = deep_merge(data, dotted_to_nested(overrides))
    try:
        return config_class.model_validate(data)
    except ValidationError as exc:
        allowed = ", ".join(sorted(config_class.model_fields))
        raise ConfigError(f"invalid {name} configuration: {exc}\nallowed keys: {allowed}") from None


class OffPolicyConfig(StrictModel):
    """Hyperparameters every off-policy actor-critic here shares (MADDPG, MATD3, MASAC, MAAC,
    SA-MARL, DSBM); each algorithm's config extends it."""

    gamma: float = Field(0.95, gt=0.0, le=1.0, description="discount factor")
    tau: float = Field(0.01, gt=0.0, le=1.0, description="Polyak rate of the target networks")
    actor_lr: float = Field(1e-3, gt=0.0)
    critic_lr: float = Field(1e-3, gt=0.0)
    batch_size: int = Field(1024, ge=1, description="transitions (environment rows) per update")
    buffer_size: int = Field(1_000_000, ge=1, description="replay capacity in environment rows")
    hidden: tuple[int, ...] = Field((64, 64), min_length=1, description="MLP widths of actor and critic")
    activation: str = Field("relu", pattern="^(relu|tanh|elu|gelu|silu|leaky_relu)$")
    layer_norm: bool = False
    max_grad_norm: float | None = Field(0.5, gt=0.0, description="gradient-norm clip; None turns it off")
    n_step: int = Field(
        1,
        ge=1,
        le=100,
        description="rewards summed before the critic's target bootstraps "
        "(n-step returns, uncorrected; 1 = one-step TD)",
    )
    noise_color: float = Field(
        0.0,
        ge=0.0,
        le=3.0,
        description="beta of the exploration noise's spectrum 1/f^beta: 0 white (an independent draw "
        "each step), 1 pink, 2 red; correlated noise is drawn per episode (samarl.algos.core.exploration)",
    )
    normalize_inputs: bool = Field(
        False,
        description="running mean/std normalisation of observations and state: the statistics "
        "grow with every recorded transition and apply when acting and to every sampled batch",
    )
