"""Fixtures shared by the whole suite."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch
from torch.overrides import TorchFunctionMode

import samarl


def _running(pid: int) -> bool:
    """The process exists and has not ended (a zombie has ended); reads /proc."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


@pytest.fixture
def process_running():
    """`process_running(pid)`: whether that process exists and has not ended."""
    return _running


# ------------------------------------------------------------------ device placement
PACKAGE = Path(samarl.__file__).parent
FACTORIES = {
    torch.zeros,
    torch.ones,
    torch.empty,
    torch.full,
    torch.arange,
    torch.linspace,
    torch.logspace,
    torch.eye,
    torch.tensor,
    torch.as_tensor,
    torch.from_numpy,
    torch.rand,
    torch.randn,
    torch.randint,
    torch.randperm,
    torch.normal,
    torch.empty_strided,
    torch.tril_indices,
    torch.triu_indices,
}


class DevicelessTensors(TorchFunctionMode):
    """While active, records (factory, file:line in the package) of every factory call made from
    samarl's code without a `device` that returns a tensor with at least one dimension.

    Such a tensor lands on the CPU: on a GPU run it fails where it meets the batch, or costs a
    host-to-device copy each time. A Python number made a 0-d tensor is exempt (torch lets a 0-d
    CPU tensor meet tensors of any device), and so is `as_tensor` of a tensor (it keeps the
    tensor's device). Calls from outside the package (the tests' own) are not recorded.
    """

    def __init__(self) -> None:
        super().__init__()
        self.found: set[tuple[str, str]] = set()

    def __torch_function__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        out = func(*args, **kwargs)
        if func in FACTORIES and kwargs.get("device") is None and isinstance(out, torch.Tensor) and out.dim() > 0:
            data = args[0] if args else kwargs.get("data")
            caller = _caller_in_package()
            if caller is not None and not (func is torch.as_tensor and isinstance(data, torch.Tensor)):
                self.found.add((func.__name__, caller))
        return out


def _caller_in_package() -> str | None:
    """file:line, relative to the package, of the innermost samarl frame calling in (None: none)."""
    frame = sys._getframe(2)  # 0: this function, 1: __torch_function__, 2: the caller of the factory
    while frame is not None:
        path = Path(frame.f_code.co_filename)
        if path.is_relative_to(PACKAGE):
            return f"{path.relative_to(PACKAGE).as_posix()}:{frame.f_lineno}"
        frame = frame.f_back
    return None


@pytest.fixture
def deviceless_tensors():
    """`with deviceless_tensors() as mode: ...`, then `mode.found` (see DevicelessTensors)."""
    return DevicelessTensors
