"""Algorithms by name, so experiments never import a specific one.

Adding an algorithm: write `algos/<name>.py` with a class that has `name`, `config_class` and
`__init__(spec, config, *, device, seed)`, put its hyperparameters in `algos/configs/<name>.toml`,
and add one line to `ALGORITHMS`.
"""

from __future__ import annotations

import importlib
from typing import Any, Mapping

import torch

from samarl.algos.core.algorithm import Algorithm
from samarl.algos.core.config import load_algorithm_config
from samarl.configbase import StrictModel
from samarl.env.config import ConfigError
from samarl.env.spec import EnvSpec

# name -> "module:Class", imported on first use so one broken algorithm cannot break the others.
ALGORITHMS: dict[str, str] = {
    "maddpg": "samarl.algos.maddpg:MADDPG",
    "matd3": "samarl.algos.matd3:MATD3",
    "masac": "samarl.algos.masac:MASAC",
    "maac": "samarl.algos.maac:MAAC",
    "dsbm": "samarl.algos.dsbm:DSBM",
    "mappo": "samarl.algos.mappo:MAPPO",
    "maa3c": "samarl.algos.maa3c:MAA3C",
    "samarl": "samarl.algos.samarl_ppo:SAMARLPPO",
    "samarl_offpolicy": "samarl.algos.samarl:SAMARL",
}


def algorithm_class(name: str) -> type:
    try:
        target = ALGORITHMS[name]
    except KeyError:
        raise ConfigError(f"unknown algorithm {name!r}; allowed: {', '.join(sorted(ALGORITHMS))}") from None
    module, _, cls = target.partition(":")
    return getattr(importlib.import_module(module), cls)


def algorithm_config(name: str, overrides: Mapping[str, Any] | None = None) -> StrictModel:
    """The validated hyperparameters of `name`: configs/<name>.toml plus overrides."""
    return load_algorithm_config(name, algorithm_class(name).config_class, overrides)


def make_algorithm(
    name: str,
    spec: EnvSpec,
    config_overrides: Mapping[str, Any] | None = None,
    *,
    device: torch.device | str = "cpu",
    seed: int = 0,
) -> Algorithm:
    """Build algorithm `name` for an environment of this spec."""
    cls = algorithm_class(name)
    return cls(spec, algorithm_config(name, config_overrides), device=device, seed=seed)
