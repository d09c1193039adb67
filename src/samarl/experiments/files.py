"""Reading and writing the files of a run directory: atomically, and with one-line errors.

Every file samarl writes is written whole (a temporary file beside it, then `os.replace`), so a
reader never sees half a file from samarl itself. A file that is damaged anyway (cut short,
emptied, edited, or not the file its name says) is reported as a `RunError` that names the file,
says what is wrong with it and what to do; no reader here lets a decoder's traceback through.
This module needs no torch, so the report reads runs without it.
"""

from __future__ import annotations

import json
import math
import os
import zipfile
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from samarl.env.config import ConfigError

RUN_JSON = "run.json"
SCENARIO_JSON = "scenario.json"
CHECKPOINT = "checkpoint.pt"
EVAL_FINAL = "eval_final.json"
TRAJECTORIES = "trajectories.npz"

DAMAGED = (
    "samarl writes whole files and whole lines, so it was changed outside samarl: restore it from a "
    "copy, or write it again ({remedy})"
)
REMEDIES = {
    RUN_JSON: "train the run again",
    SCENARIO_JSON: "train the run again",
    "eval.jsonl": "train the run again",
    "episodes.jsonl": "train the run again",
    EVAL_FINAL: "`samarl eval RUN`",
    TRAJECTORIES: "delete it; `samarl view RUN` or `samarl eval RUN` records the episodes again",
}


class RunError(ConfigError):
    """A run directory that lacks a file or whose files do not fit together."""


def damaged(path: Path, what: str) -> RunError:
    """The error for a damaged file: its path, what is wrong, what to do."""
    remedy = REMEDIES.get(path.name, "run the command that wrote it again")
    return RunError(f"{path} is damaged: {what}; {DAMAGED.format(remedy=remedy)}")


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
    """A JSON object from `path`; a missing file, invalid JSON or another JSON value is a `RunError`."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise RunError(f"{path} does not exist; is {path.parent} a run directory?") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise damaged(path, "not valid JSON" if not path.stat().st_size else f"not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise damaged(path, f"a JSON {type(data).__name__} where an object belongs")
    return data


def read_jsonl(path: str | os.PathLike, required: Sequence[str] = ()) -> list[dict[str, Any]]:
    """The records of a JSON-lines log, each an object holding `required`; a missing file is no
    records. An unterminated last line is a write in progress (or cut by a crash) and is left out;
    any other bad line is a `RunError` naming its number."""
    path = Path(path)
    if not path.exists():
        return []
    text = path.read_text(errors="replace")
    lines = text.split("\n")
    if not text.endswith("\n"):
        lines = lines[:-1]
    records = []
    for k, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
        except json.JSONDecodeError:
            record = None
        if not isinstance(record, dict) or any(key not in record for key in required):
            raise damaged(
                path, f"line {k} is not a JSON object with {', '.join(map(repr, required)) or 'fields'}: {line[:60]!r}"
            )
        records.append(record)
    return records


def read_npz(path: str | os.PathLike, required: Sequence[str] = ()) -> dict[str, np.ndarray]:
    """Every array of an .npz file, which must hold `required`; a missing, cut or foreign file is a `RunError`."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except FileNotFoundError:
        raise RunError(f"{path} does not exist; is {path.parent} a run directory?") from None
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as exc:
        raise damaged(path, f"not a readable .npz archive ({type(exc).__name__}: {exc})") from None
    missing = [k for k in required if k not in arrays]
    if missing:
        raise damaged(path, f"it lacks the arrays {', '.join(missing)}")
    return arrays


RUN_FIELDS = {"trainer": dict, "algorithm": str, "algorithm_config": dict, "env_spec": dict}


def read_run_json(run_dir: str | os.PathLike) -> dict[str, Any]:
    """A run's run.json, checked to hold what the commands read from it."""
    path = Path(run_dir) / RUN_JSON
    meta = read_json(path)
    for key, kind in RUN_FIELDS.items():
        if not isinstance(meta.get(key), kind):
            raise damaged(path, f"{key!r} is {'missing' if key not in meta else 'not a ' + kind.__name__}")
    if not isinstance(meta["trainer"].get("seed"), int):
        raise damaged(path, "'trainer' has no integer 'seed'")
    return meta
