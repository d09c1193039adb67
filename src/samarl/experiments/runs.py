"""The run directory: the files `samarl train`, `samarl eval` and `samarl sweep` share.

    run.json          what ran: trainer config, algorithm and its hyperparameters, env spec, preset
    scenario.json     the resolved scenario configuration
    episodes.jsonl    one line per finished training episode
    eval.jsonl        one line per in-training evaluation
    tb/               TensorBoard events
    checkpoint.pt     the trainer's checkpoint (samarl.algos.core.trainer)
    eval_final.json   the final evaluation (samarl.experiments.final_eval)
    trajectories.npz  the recorded episodes of the final evaluation

A baseline evaluation (`samarl eval --policy scripted --out DIR`) writes only scenario.json,
eval_final.json and trajectories.npz. docs/pipeline.md describes every field.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch
from torch import nn

from samarl import checkpoint
from samarl.algos.core.algorithm import Algorithm
from samarl.algos.core.trainer import CHECKPOINT_FORMAT
from samarl.algos.registry import make_algorithm
from samarl.env.config import ScenarioConfig, load_config
from samarl.env.spec import EXTRAS, EnvSpec

# The files' names and the readers and writers, re-exported: every command reaches them here.
from samarl.experiments.files import (
    CHECKPOINT,
    EVAL_FINAL,
    RUN_JSON,
    SCENARIO_JSON,
    TRAJECTORIES,
    RunError,
    damaged,
    finite_or_none,
    read_json,
    read_jsonl,
    read_npz,
    read_run_json,
    write_json_atomic,
    write_npz_atomic,
    write_text_atomic,
)


def read_scenario(run_dir: str | os.PathLike) -> ScenarioConfig:
    """The resolved scenario the run trained (or the baseline was evaluated) on."""
    path = Path(run_dir) / SCENARIO_JSON
    data = read_json(path)
    missing = [name for name in ScenarioConfig.model_fields if name not in data]
    if missing:  # a resolved scenario names every section; defaults would stand in for the lost ones
        raise damaged(path, f"it lacks {', '.join(missing)} of a resolved scenario")
    return load_config(data)


def training_seed(run_dir: str | os.PathLike) -> int:
    return read_run_json(run_dir)["trainer"]["seed"]


POLICY_FORMAT = "samarl-policy-1"
"""The `format` of a policy checkpoint (`export_policy`): networks and normalisers only."""


def export_policy(run_dir: str | os.PathLike, out_dir: str | os.PathLike) -> Path:
    """Write the policy of a trained run to `out_dir` as a run directory of its own (run.json,
    scenario.json, checkpoint.pt) that `samarl eval` and `view` read like the run itself.

    Its checkpoint.pt holds only tensors and plain data (the algorithm's networks and normalisers,
    the env steps it was trained for): no optimiser, replay, environment or generator state, so it
    is small (kilobytes) and loads with `torch.load(..., weights_only=True)`, which cannot run
    code. It cannot resume training; the run directory it came from can."""
    run_dir, out_dir = Path(run_dir), Path(out_dir)
    algo, env_steps = load_policy(run_dir)
    modules = {
        attr: {k: v.detach().cpu().clone() for k, v in getattr(algo, attr).state_dict().items()}
        for attr in algo.checkpointed
        if isinstance(getattr(algo, attr), nn.Module)
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    meta = read_run_json(run_dir)
    meta["policy_only"] = True
    meta["trainer"] = {**meta["trainer"], "run_dir": out_dir.name}  # where it now is, not where it trained
    meta["exported_from"] = {"env_steps": env_steps, "eval": _last_eval(run_dir)}
    write_json_atomic(out_dir / RUN_JSON, meta)
    write_json_atomic(out_dir / SCENARIO_JSON, read_json(run_dir / SCENARIO_JSON))
    payload = {
        "format": POLICY_FORMAT,
        "counters": {"env_steps": env_steps},
        "algo": {"name": algo.name, "modules": modules},
    }
    checkpoint.save(payload, out_dir / CHECKPOINT)
    return out_dir


def _last_eval(run_dir: Path) -> dict[str, Any] | None:
    records = read_jsonl(run_dir / "eval.jsonl", required=("env_step",))
    return records[-1] if records else None


def run_spec(meta: dict[str, Any]) -> EnvSpec:
    """The environment spec a run trained on, from its run.json. A run written before the extras
    were named has none listed: every environment then gave all of them, the scene labels only
    where the task had scenes."""
    fields = dict(meta["env_spec"])
    if "extras" not in fields:
        fields["extras"] = tuple(name for name in EXTRAS if name != "scene" or fields["n_scenes"] > 0)
    return EnvSpec(**fields)


def load_policy(run_dir: str | os.PathLike, device: torch.device | str = "cpu") -> tuple[Algorithm, int]:
    """The trained algorithm of a run, ready to `act`, and the env steps of its checkpoint.

    The algorithm is rebuilt as `train` built it (name, hyperparameters and seed from run.json),
    and only its networks are loaded from checkpoint.pt: acting needs neither the optimisers
    nor the replay buffer. The checkpoint is memory-mapped, so the replay it holds is not read.
    """
    run_dir = Path(run_dir)
    meta = read_run_json(run_dir)
    path = run_dir / CHECKPOINT
    if not path.exists():
        raise RunError(f"{path} does not exist: the run has not saved a checkpoint yet (train it first)")
    # Data only (samarl.checkpoint): a checkpoint cannot run code. A training checkpoint is
    # memory-mapped, so the replay and environment state it holds are not read.
    payload = checkpoint.load(path, mmap=not meta.get("policy_only"))
    expected = POLICY_FORMAT if meta.get("policy_only") else CHECKPOINT_FORMAT
    if payload.get("format") != expected:
        raise RunError(
            f"{path} has checkpoint format {payload.get('format')!r} where run.json says {expected!r}: "
            + (
                "export the policy again with `samarl export`"
                if meta.get("policy_only")
                else "train the run again with this version"
            )
        )
    spec = run_spec(meta)
    algo = make_algorithm(
        meta["algorithm"], spec, meta["algorithm_config"], device=device, seed=int(meta["trainer"]["seed"])
    )
    state = payload["algo"]
    if state["name"] != algo.name:
        raise RunError(f"{path} holds a {state['name']!r} checkpoint but run.json names {algo.name!r}")
    for attr in algo.saved_modules(state):
        module = getattr(algo, attr)
        if isinstance(module, nn.Module):
            module.load_state_dict(state["modules"][attr])
    return algo, int(payload["counters"]["env_steps"])


__all__ = [
    "RUN_JSON",
    "SCENARIO_JSON",
    "CHECKPOINT",
    "EVAL_FINAL",
    "TRAJECTORIES",
    "RunError",
    "finite_or_none",
    "write_json_atomic",
    "write_npz_atomic",
    "write_text_atomic",
    "read_json",
    "read_jsonl",
    "read_npz",
    "read_run_json",
    "read_scenario",
    "training_seed",
    "load_policy",
    "export_policy",
    "POLICY_FORMAT",
]
