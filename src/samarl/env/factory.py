"""Building environments from presets: the package's front door."""

from __future__ import annotations

from typing import Any, Callable, Mapping

import torch

from samarl.env.config import ScenarioConfig, load_config


def resolve_config(
    preset: str | ScenarioConfig | Mapping[str, Any],
    overrides: Mapping[str, Any] | None = None,
    **section_overrides: Any,
) -> ScenarioConfig:
    """Preset plus overrides. `overrides` may use dotted keys; keyword overrides are whole
    sections as mappings (``reward={"w_track": 2.0}``) or ``section__field=value``."""
    merged: dict[str, Any] = dict(overrides or {})
    sections = set(ScenarioConfig.model_fields)
    for key, value in section_overrides.items():
        if key.split("__")[0] not in sections:
            # Most likely a misspelt or misplaced argument (`num_env=`, `seed=` to the PettingZoo
            # builder), not a configuration section: say both.
            raise TypeError(
                f"unexpected keyword argument {key!r}: a keyword here is either a parameter of the builder or a "
                f"configuration section ({', '.join(sorted(sections))}, or section__field)"
            )
        merged[key.replace("__", ".")] = value
    return load_config(preset, merged)


def make_env(
    preset: str | ScenarioConfig | Mapping[str, Any] = "4v2-calm",
    num_envs: int = 1,
    device: str | torch.device = "cpu",
    seed: int | None = None,
    autoreset: bool = False,
    overrides: Mapping[str, Any] | None = None,
    workers: int = 1,
    worker_spin_s: float | None = None,
    scenario: Callable[[ScenarioConfig], Any] | None = None,
    **section_overrides: Any,
):
    """A batched `TrackingEnv` of `num_envs` worlds, or with `workers` > 1 a `ShardedEnv` that
    steps them in that many processes (CPU only; see `samarl.env.sharded` for what differs;
    `worker_spin_s`: how long its processes poll before they block, default `sharded.SPIN_S`).
    `scenario`: a `TrackingScenario` subclass (called with the resolved configuration) whose
    hooks replace the tracking task's (samarl.env.scenario); one process only.

    >>> env = make_env("4v2-calm", num_envs=16, seed=0, reward={"w_track": 2.0})
    >>> result = env.reset()
    >>> result = env.step(torch.zeros(16, env.n_agents, 3))
    """
    from samarl.env.tracking_env import TrackingEnv

    if workers < 1:
        raise ValueError(f"workers={workers} must be at least 1")
    if worker_spin_s is not None and workers == 1:
        raise ValueError("worker_spin_s applies to worker processes: it needs workers > 1")
    if scenario is not None and workers > 1:
        raise ValueError("scenario= runs in one process: use workers=1 (the worker processes build the default task)")
    cfg = resolve_config(preset, overrides, **section_overrides)
    if workers > 1:
        from samarl.env.sharded import SPIN_S, ShardedEnv

        spin = SPIN_S if worker_spin_s is None else worker_spin_s
        return ShardedEnv(
            cfg, num_envs=num_envs, workers=workers, seed=seed, autoreset=autoreset, device=device, spin_s=spin
        )
    task = None if scenario is None else scenario(cfg)
    return TrackingEnv(cfg, num_envs=num_envs, device=device, seed=seed, autoreset=autoreset, scenario=task)


def make_parallel_env(
    preset: str | ScenarioConfig | Mapping[str, Any] = "4v2-calm",
    device: str | torch.device = "cpu",
    overrides: Mapping[str, Any] | None = None,
    render_mode: str | None = None,
    **section_overrides: Any,
):
    """A PettingZoo `ParallelEnv` over one world of the preset."""
    from samarl.env.pettingzoo_env import TrackingParallelEnv

    cfg = resolve_config(preset, overrides, **section_overrides)
    return TrackingParallelEnv(cfg, device=device, render_mode=render_mode)
