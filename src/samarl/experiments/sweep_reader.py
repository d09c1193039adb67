"""Reading a sweep directory for the report: every run's files, checked, into plain records.

Layout read (every number in the report comes from these files):

    DIR/ALGO/PRESET/seedS/run.json           trainer config, algorithm and hyperparameters, preset
    DIR/ALGO/PRESET/seedS/scenario.json      the resolved scenario
    DIR/ALGO/PRESET/seedS/episodes.jsonl     one line per finished training episode ("episode", "return", ...),
                                             or instead returns.npz ("returns" in episode order:
                                             the committed summaries of `samarl summarize`)
    DIR/ALGO/PRESET/seedS/eval.jsonl         one line per in-training evaluation ("env_step", "accuracy_mean", ...)
    DIR/ALGO/PRESET/seedS/eval_final.json    the final evaluation, when the run is complete:
        {"episodes": E, "seed": s, "checkpoint_env_steps": n,
         "metrics": {name: [E floats]}, "summary": {name: {"mean", "lo", "hi", "n"}}}
    DIR/ALGO/PRESET/seedS/trajectories.npz   recorded evaluation episodes, time first (optional)
    DIR/_reference/POLICY/PRESET/eval_final.json   non-learning references (scripted, random), or
    DIR/_reference/POLICY/PRESET/seedS/eval_final.json   one per training seed S, on that seed's
                                             final-evaluation worlds (the demo writes these)
    DIR/sweep.json                           the sweep's record; a run's "seconds" there is its wall time

A file that does not fit is a `ReportError` naming it and what was expected.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from samarl.experiments.files import RunError, read_jsonl, read_npz
from samarl.viz import figures

PAPER_SCALES = ("4v2", "6v3", "12v4")
CONDITIONS = ("calm", "interfered")
REFERENCE_DIR = "_reference"
RETURNS_NPZ = "returns.npz"


class ReportError(ValueError):
    """A sweep directory that cannot be reported: the message names the path and what was expected."""


# ------------------------------------------------------------------------------ reading


@dataclasses.dataclass
class Run:
    algorithm: str
    preset: str
    seed: int
    path: Path
    meta: dict[str, Any]  # run.json
    scenario: dict[str, Any]  # scenario.json
    returns: np.ndarray  # [episodes] training episode returns in episode order
    final: dict[str, Any] | None  # eval_final.json; None while the run is incomplete
    wall_seconds: float | None = None
    """The training's own clock at its last evaluation (eval.jsonl's wall_s, summed over resumed
    sittings), else DIR/sweep.json's "seconds" for the run (which counts only the last sitting)."""
    curve: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2)))
    """[evaluations, 2]: (env step, accuracy) of every in-training evaluation (eval.jsonl)."""


@dataclasses.dataclass
class Reference:
    policy: str
    preset: str
    path: Path
    final: dict[str, Any]
    seed: int | None = None  # the training seed whose final-evaluation worlds it ran on (a seedS folder)


@dataclasses.dataclass
class Sweep:
    root: Path
    runs: list[Run]
    references: list[Reference]

    def algorithms(self) -> list[str]:
        return figures.algorithm_order({r.algorithm for r in self.runs})

    def presets(self) -> list[str]:
        return preset_order({r.preset for r in self.runs} | {r.preset for r in self.references})

    def cell(self, algorithm: str, preset: str) -> list[Run]:
        return sorted((r for r in self.runs if r.algorithm == algorithm and r.preset == preset), key=lambda r: r.seed)

    def cells(self):
        """(preset, algorithm, runs by seed) for every pair that has runs, presets first."""
        for preset in self.presets():
            for algo in self.algorithms():
                runs = self.cell(algo, preset)
                if runs:
                    yield preset, algo, runs


def normalize_preset(name: str) -> str:
    """A bare scale ('4v2') means '4v2-calm', as everywhere else in samarl."""
    return name if "-" in name else f"{name}-calm"


def preset_order(names) -> list[str]:
    """The paper's six scenarios (calm row, then interfered), then any others by name."""
    paper = [f"{s}-{c}" for c in CONDITIONS for s in PAPER_SCALES]
    return [p for p in paper if p in names] + sorted(set(names) - set(paper))


def _read_json(path: Path, expected: str) -> Any:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise ReportError(f"{path}: missing; expected {expected}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ReportError(f"{path}: not valid JSON ({exc}); expected {expected}") from None


def _read_pairs(path: Path, x: str, y: str) -> np.ndarray:
    """[records, 2]: the numbers (x, y) of every record of a JSON-lines log, sorted by x; no file
    yet means no records. An unterminated last line is a write in progress and is left out
    (files.read_jsonl); any other bad line is an error."""
    try:
        records = read_jsonl(path, required=(x, y))
    except RunError as exc:
        raise ReportError(str(exc)) from None
    return _pairs(records, path, x, y)


def _pairs(records: list[dict[str, Any]], path: Path, x: str, y: str) -> np.ndarray:
    """[records, 2]: (x, y) of records already read from `path`, sorted by x."""
    pairs = []
    for k, rec in enumerate(records, start=1):
        try:
            pairs.append((float(rec[x]), float(rec[y])))
        except (TypeError, ValueError):
            raise ReportError(f"{path} record {k}: {x!r} and {y!r} must be numbers, got {rec}") from None
    return np.array(sorted(pairs), dtype=float).reshape(-1, 2)


FINAL_FORMAT = (
    '{"episodes": E, "seed": s, "checkpoint_env_steps": n, "metrics": {name: [E floats]}, '
    '"summary": {...}} with metrics.accuracy'
)


def _validate_final(path: Path, data: Any) -> dict[str, Any]:
    expected = FINAL_FORMAT
    if not isinstance(data, dict) or not isinstance(data.get("metrics"), dict):
        raise ReportError(f"{path}: expected {expected}")
    for name, values in data["metrics"].items():
        if (
            not isinstance(values, list)
            or not values
            or not all(isinstance(v, (int, float)) or v is None for v in values)
        ):
            raise ReportError(f"{path}: metrics.{name} must be a non-empty list of numbers; expected {expected}")
        if "episodes" in data and len(values) != data["episodes"]:
            raise ReportError(f"{path}: metrics.{name} has {len(values)} values for episodes={data['episodes']}")
    if "accuracy" not in data["metrics"]:
        raise ReportError(f"{path}: metrics.accuracy is missing; expected {expected}")
    return data


def _load_run(algorithm: str, preset_dir: Path, seed: int, path: Path) -> Run:
    meta = _read_json(path / "run.json", "the run's metadata written by the trainer")
    if not isinstance(meta, dict):
        raise ReportError(f"{path / 'run.json'}: expected a JSON object")
    if meta.get("algorithm", algorithm) != algorithm:
        raise ReportError(
            f"{path / 'run.json'}: algorithm {meta['algorithm']!r} does not match its folder {algorithm!r}"
        )
    preset = normalize_preset(preset_dir.name)
    if "preset" in meta and normalize_preset(str(meta["preset"])) != preset:
        raise ReportError(
            f"{path / 'run.json'}: preset {meta['preset']!r} does not match its folder {preset_dir.name!r}"
        )
    scenario = _read_json(path / "scenario.json", "the resolved scenario configuration")
    final_path = path / "eval_final.json"
    final = _validate_final(final_path, _read_json(final_path, FINAL_FORMAT)) if final_path.exists() else None
    returns = _read_returns(path)
    run = Run(algorithm, preset, seed, path, meta, scenario, returns, final)
    evals = path / "eval.jsonl"
    try:
        records = read_jsonl(evals, required=("env_step", "accuracy_mean"))
    except RunError as exc:
        raise ReportError(str(exc)) from None
    run.curve = _pairs(records, evals, "env_step", "accuracy_mean")  # (env step, accuracy)
    clock = [float(r["wall_s"]) for r in records if isinstance(r.get("wall_s"), (int, float))]
    run.wall_seconds = max(clock) if clock else None
    return run


def _read_returns(path: Path) -> np.ndarray:
    """[episodes]: the training returns in episode order, from episodes.jsonl, else from the
    summary's returns.npz; neither yet means none."""
    if (path / "episodes.jsonl").exists() or not (path / RETURNS_NPZ).exists():
        return _read_pairs(path / "episodes.jsonl", "episode", "return")[:, 1]
    try:
        returns = read_npz(path / RETURNS_NPZ, required=("returns",))["returns"]
    except RunError as exc:
        raise ReportError(str(exc)) from None
    if returns.ndim != 1 or not np.issubdtype(returns.dtype, np.floating):
        raise ReportError(
            f"{path / RETURNS_NPZ}: 'returns' must be a 1-D array of floats, got {returns.dtype} {returns.shape}"
        )
    return returns.astype(np.float64)


def _subdirs(path: Path) -> list[Path]:
    return sorted(p for p in path.iterdir() if p.is_dir() and not p.name.startswith("."))


def _sweep_seconds(root: Path) -> dict[str, float]:
    """{run path relative to root: wall seconds} from the sweep's own record, DIR/sweep.json
    (`runs`: [{"path", "seconds", ...}]), for the runs whose entry has "seconds"."""
    path = root / "sweep.json"
    if not path.exists():
        return {}
    data = _read_json(path, 'the sweep record {"grid": ..., "runs": [{"path": ..., ...}]}')
    runs = data.get("runs") if isinstance(data, dict) else None
    if not isinstance(runs, list):
        raise ReportError(f"{path}: expected an object with a list 'runs'")
    return {
        Path(e["path"]).as_posix(): float(e["seconds"])
        for e in runs
        if isinstance(e, dict) and isinstance(e.get("path"), str) and isinstance(e.get("seconds"), (int, float))
    }


def load_sweep(root: str | os.PathLike, skip: str | os.PathLike | None = None) -> Sweep:
    """Read every run under `root` (`skip`: a folder to leave out, the report's own output)."""
    root = Path(root)
    layout = "DIR/ALGO/PRESET/seedS/ holding run.json, scenario.json and episodes.jsonl"
    if not root.is_dir():
        raise ReportError(f"{root}: not a directory; expected a sweep directory {layout}")
    skip = Path(skip).resolve() if skip is not None else None
    runs: list[Run] = []
    for algo_dir in _subdirs(root):
        if algo_dir.name.startswith("_") or algo_dir.resolve() == skip:
            continue
        for preset_dir in _subdirs(algo_dir):
            for seed_dir in _subdirs(preset_dir):
                m = re.fullmatch(r"seed(\d+)", seed_dir.name)
                if m:
                    runs.append(_load_run(algo_dir.name, preset_dir, int(m[1]), seed_dir))
    if not runs:
        raise ReportError(f"{root}: no training runs found; expected {layout}")
    for run, seconds in _sweep_seconds(root).items():
        for r in runs:
            if r.path.relative_to(root).as_posix() == run and r.wall_seconds is None:
                r.wall_seconds = seconds
    references: list[Reference] = []
    ref_root = root / REFERENCE_DIR
    if ref_root.is_dir():
        for policy_dir in _subdirs(ref_root):
            for preset_dir in _subdirs(policy_dir):
                # one evaluation (PRESET/eval_final.json) or one per training seed's worlds (PRESET/seedS/)
                found = [(None, preset_dir / "eval_final.json")] + [
                    (int(m[1]), d / "eval_final.json")
                    for d in _subdirs(preset_dir)
                    if (m := re.fullmatch(r"seed(\d+)", d.name))
                ]
                for seed, path in found:
                    if path.exists():
                        final = _validate_final(path, _read_json(path, FINAL_FORMAT))
                        references.append(
                            Reference(policy_dir.name, normalize_preset(preset_dir.name), path, final, seed)
                        )
    return Sweep(root, runs, references)


__all__ = ["ReportError", "Run", "Reference", "Sweep", "load_sweep", "normalize_preset", "preset_order", "FINAL_FORMAT"]
