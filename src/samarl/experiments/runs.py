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

import json
import math
import os
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import torch
from torch import nn

from samarl import checkpoint
from samarl.algos.core.algorithm import Algorithm
from samarl.algos.core.trainer import CHECKPOINT_FORMAT
from samarl.algos.registry import make_algorithm
from samarl.env.config import ConfigError, ScenarioConfig, load_config
from samarl.env.spec import EnvSpec

RUN_JSON = "run.json"
SCENARIO_JSON = "scenario.json"
CHECKPOINT = "checkpoint.pt"
EVAL_FINAL = "eval_final.json"
TRAJECTORIES = "trajectories.npz"


class RunError(ConfigError):
    """A run directory that lacks a file or whose files do not fit together."""


def finite_or_none(value: float) -> float | None:
    """Strict JSON has no NaN or infinity: a metric without a value (or an unbounded interval
    from one sample) is written as null."""
    value = float(value)
    return value if math.isfinite(value) else None


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write `text`: a temporary file beside `path`, then `os.replace` (a reader never sees half a file)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
    return path


def write_json_atomic(path: str | os.PathLike, data: Any) -> Path:
    """Write `data` as strict JSON, atomically (`write_text_atomic`)."""
    return write_text_atomic(path, json.dumps(data, indent=1, allow_nan=False) + "\n")


def write_npz_atomic(path: str | os.PathLike, arrays: Mapping[str, np.ndarray]) -> Path:
    """Write compressed arrays: a temporary file beside `path`, then `os.replace`."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:  # a file object: np.savez would append ".npz" to a name
        np.savez_compressed(fh, **arrays)
    os.replace(tmp, path)
    return path


def read_json(path: str | os.PathLike) -> dict[str, Any]:
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise RunError(f"{path} does not exist; is {path.parent} a run directory?") from None
    except json.JSONDecodeError as exc:
        raise RunError(f"{path} is not valid JSON: {exc}") from None


def read_scenario(run_dir: str | os.PathLike) -> ScenarioConfig:
    """The resolved scenario the run trained (or the baseline was evaluated) on."""
    return load_config(read_json(Path(run_dir) / SCENARIO_JSON))


def training_seed(run_dir: str | os.PathLike) -> int:
    return int(read_json(Path(run_dir) / RUN_JSON)["trainer"]["seed"])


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
    modules = {attr: {k: v.detach().cpu().clone() for k, v in getattr(algo, attr).state_dict().items()}
               for attr in algo.checkpointed if isinstance(getattr(algo, attr), nn.Module)}
    out_dir.mkdir(parents=True, exist_ok=True)
    meta = read_json(run_dir / RUN_JSON)
    meta["policy_only"] = True
    meta["trainer"] = {**meta["trainer"], "run_dir": out_dir.name}  # where it now is, not where it trained
    meta["exported_from"] = {"env_steps": env_steps, "eval": _last_eval(run_dir)}
    write_json_atomic(out_dir / RUN_JSON, meta)
    write_json_atomic(out_dir / SCENARIO_JSON, read_json(run_dir / SCENARIO_JSON))
    payload = {"format": POLICY_FORMAT, "counters": {"env_steps": env_steps},
               "algo": {"name": algo.name, "modules": modules}}
    checkpoint.save(payload, out_dir / CHECKPOINT)
    return out_dir


def _last_eval(run_dir: Path) -> dict[str, Any] | None:
    path = run_dir / "eval.jsonl"
    if not path.exists():
        return None
    lines = [line for line in path.read_text().splitlines() if line.strip()]
    return json.loads(lines[-1]) if lines else None


def load_policy(run_dir: str | os.PathLike, device: torch.device | str = "cpu") -> tuple[Algorithm, int]:
    """The trained algorithm of a run, ready to `act`, and the env steps of its checkpoint.

    The algorithm is rebuilt as `train` built it (name, hyperparameters and seed from run.json),
    and only its networks are loaded from checkpoint.pt: acting needs neither the optimisers
    nor the replay buffer. The checkpoint is memory-mapped, so the replay it holds is not read.
    """
    run_dir = Path(run_dir)
    meta = read_json(run_dir / RUN_JSON)
    path = run_dir / CHECKPOINT
    if not path.exists():
        raise RunError(f"{path} does not exist: the run has not saved a checkpoint yet (train it first)")
    # Data only (samarl.checkpoint): a checkpoint cannot run code. A training checkpoint is
    # memory-mapped, so the replay and environment state it holds are not read.
    payload = checkpoint.load(path, mmap=not meta.get("policy_only"))
    expected = POLICY_FORMAT if meta.get("policy_only") else CHECKPOINT_FORMAT
    if payload.get("format") != expected:
        raise RunError(f"{path} has checkpoint format {payload.get('format')!r} where run.json says {expected!r}: "
                       + ("export the policy again with `samarl export`" if meta.get("policy_only")
                          else "train the run again with this version"))
    spec = EnvSpec(**meta["env_spec"])
    algo = make_algorithm(meta["algorithm"], spec, meta["algorithm_config"], device=device, seed=int(meta["trainer"]["seed"]))
    state = payload["algo"]
    if state["name"] != algo.name:
        raise RunError(f"{path} holds a {state['name']!r} checkpoint but run.json names {algo.name!r}")
    for attr in algo.checkpointed:
        module = getattr(algo, attr)
        if isinstance(module, nn.Module):
            module.load_state_dict(state["modules"][attr])
    return algo, int(payload["counters"]["env_steps"])


__all__ = [
    "RUN_JSON", "SCENARIO_JSON", "CHECKPOINT", "EVAL_FINAL", "TRAJECTORIES", "RunError",
    "finite_or_none", "write_json_atomic", "write_npz_atomic", "read_json", "read_scenario",
    "training_seed", "load_policy", "export_policy", "POLICY_FORMAT",
]
