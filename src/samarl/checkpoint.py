"""Checkpoints as data: tensors and plain Python values only, loaded without running code.

`torch.load(..., weights_only=False)` unpickles whatever the file names, so a run directory from
someone else could execute code on load. A samarl checkpoint holds only what PyTorch's weights-only
unpickler accepts (tensors, numbers, strings, None, and lists, tuples and dicts of them); the two
kinds of value the training state has beyond those are written in a tagged plain form:

- a numpy array (numpy's global generator state, the MPE adapter's worlds) as
  ``{"__ndarray__": tensor}``, numpy scalars as Python numbers;
- the simulator's `TensorState` dataclasses are turned into dicts by their owner
  (`TensorState.as_dict`, rebuilt by `TensorState.from_dict` on the owner's own template), so no
  class name is ever read from the file.

`save` writes atomically (a temporary file, then a rename), `load` turns every way a file can be
unreadable into one `CheckpointError` that names the file, what is wrong and what to do.
"""

from __future__ import annotations

import os
import pickle
import re
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

from samarl.env.config import ConfigError

_NDARRAY = "__ndarray__"


class CheckpointError(ConfigError):
    """A checkpoint file that is missing, damaged, or holds more than data."""


def to_plain(value: Any, where: str = "checkpoint") -> Any:
    """`value` with numpy arrays and scalars in plain form; anything else that is not data is refused
    (TypeError naming where it sits), so a checkpoint never depends on pickling an object."""
    if isinstance(value, torch.Tensor):
        # torch.save writes a view's whole storage (a slice of the filled rows of a buffer would
        # carry every row of its capacity): a tensor smaller than its storage is written as a copy.
        whole = value.numel() * value.element_size() >= value.untyped_storage().nbytes()
        return value if whole else value.clone()
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, np.ndarray):
        return {_NDARRAY: torch.from_numpy(np.ascontiguousarray(value).copy())}
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {k: to_plain(v, f"{where}[{k!r}]") for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        items = [to_plain(v, f"{where}[{i}]") for i, v in enumerate(value)]
        return items if isinstance(value, list) else tuple(items)
    raise TypeError(
        f"{where} is a {type(value).__name__}, which a checkpoint cannot hold as data; "
        "give its owner a state_dict of tensors and plain values"
    )


def from_plain(value: Any) -> Any:
    """The inverse of `to_plain`."""
    if isinstance(value, dict):
        if set(value) == {_NDARRAY}:
            return value[_NDARRAY].numpy()
        return {k: from_plain(v) for k, v in value.items()}
    if isinstance(value, list):
        return [from_plain(v) for v in value]
    if isinstance(value, tuple):
        return tuple(from_plain(v) for v in value)
    return value


def save(payload: dict[str, Any], path: str | os.PathLike) -> Path:
    """Write `payload` (in plain form) to `path` atomically: a killed save leaves the old file."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(to_plain(payload), tmp)
    os.replace(tmp, path)
    return path


def load(path: str | os.PathLike, *, mmap: bool = False) -> dict[str, Any]:
    """The payload of the checkpoint at `path`, read with the weights-only unpickler; any failure is
    a one-line `CheckpointError`."""
    path = Path(path)
    if not path.exists():
        raise CheckpointError(f"{path}: no such checkpoint")
    if path.stat().st_size == 0:
        raise CheckpointError(
            f"{path} is empty (a save was cut off before it wrote anything); "
            "delete it and train again, or restore it from a copy"
        )
    mmap = mmap and zipfile.is_zipfile(path)  # PyTorch maps only its zip format; read anything else whole
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True, mmap=mmap)
    except Exception as exc:  # noqa: BLE001 - every way a file can be unreadable ends in one message
        text = str(exc)
        code = re.search(r"GLOBAL ([\w.]+)", text)
        if code:
            raise CheckpointError(
                f"{path} holds code to run on load ({code.group(1)}), not only tensors and data: refused. A samarl "
                "checkpoint never does; if the file comes from an older samarl, train again, or load it yourself with "
                "torch.load(..., weights_only=False) only if you trust where it came from"
            ) from None
        raise CheckpointError(
            f"{path} is damaged or truncated (not a readable checkpoint: {_reason(exc)}); delete it "
            "and train again, or restore it from a copy"
        ) from None
    if not isinstance(payload, dict):
        raise CheckpointError(f"{path} holds a {type(payload).__name__}, not a samarl checkpoint")
    return from_plain(payload)


def _reason(exc: Exception) -> str:
    """What went wrong, in a line. PyTorch's weights-only errors open with a paragraph of advice on
    the unsafe load; the cause is the paragraph after it."""
    paragraphs = [p.strip() for p in str(exc).split("\n\n") if p.strip()]
    if paragraphs and paragraphs[0].startswith("Weights only load failed"):
        paragraphs = paragraphs[1:]
    line = paragraphs[0].splitlines()[0] if paragraphs else ""
    line = line.removeprefix("WeightsUnpickler error:").strip()
    if line.startswith("PytorchStreamReader"):
        line = line.split(". ")[0]
    line = (
        f"{type(exc).__name__}: {line}"
        if line and not isinstance(exc, (RuntimeError, pickle.UnpicklingError))
        else line or type(exc).__name__
    )
    return line if len(line) <= 160 else line[:157] + "..."


__all__ = ["CheckpointError", "load", "save", "to_plain", "from_plain"]
