"""Every tensor the environment makes while it runs names its device.

A tensor made without a device lands on the CPU. On a CPU run nothing notices; on a GPU run it
fails as soon as it meets the batch, or costs a host-to-device copy every step. Without a GPU
the mistake can still be seen where it is made: while `reset` and `step` run, every
factory call (`torch.zeros`, `torch.arange`, `torch.tensor`, `torch.as_tensor` of an array, ...)
that makes a tensor with at least one dimension must say where it goes; so must the scripted
controller. A Python number turned into a 0-d tensor is exempt: torch lets a 0-d CPU tensor meet
tensors of any device.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from torch.overrides import TorchFunctionMode

import samarl
from samarl.env.scripted import ScriptedController

FACTORIES = {
    torch.zeros, torch.ones, torch.empty, torch.full, torch.arange, torch.linspace, torch.logspace, torch.eye,
    torch.tensor, torch.as_tensor, torch.from_numpy, torch.rand, torch.randn, torch.randint, torch.randperm,
    torch.normal, torch.empty_strided, torch.tril_indices, torch.triu_indices,
}


class DevicelessTensors(TorchFunctionMode):
    """Records (factory, samarl file:line) of every deviceless factory call that makes a tensor with a dimension."""

    def __init__(self) -> None:
        super().__init__()
        self.found: set[tuple[str, str]] = set()

    def __torch_function__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        out = func(*args, **kwargs)
        if func in FACTORIES and kwargs.get("device") is None and isinstance(out, torch.Tensor) and out.dim() > 0:
            data = args[0] if args else kwargs.get("data")
            if func is torch.as_tensor and isinstance(data, torch.Tensor):
                return out  # keeps its input's device
            self.found.add((func.__name__, _caller_in_package()))
        return out


PACKAGE = Path(samarl.__file__).parent


def _caller_in_package() -> str:
    """file:line, relative to the package, of the innermost samarl frame calling in."""
    frame = sys._getframe(2)
    while frame is not None:
        path = Path(frame.f_code.co_filename)
        if path.is_relative_to(PACKAGE):
            return f"{path.relative_to(PACKAGE).as_posix()}:{frame.f_lineno}"
        frame = frame.f_back
    return "outside samarl"


CASES = {
    "acoustic, obstacles, passive sonar": ("12v4-interfered", {}),
    "ideal network": ("12v4-interfered", {"network.kind": "ideal"}),
    "ALOHA": ("4v2-calm", {"network.schedule.mac": "aloha"}),
    "faults (per-world Hungarian)": ("6v3-interfered", {"episode.failed_auvs": [1], "episode.fail_at_step": 5}),
}


@pytest.mark.parametrize("case", list(CASES))
def test_reset_and_step_make_every_tensor_on_a_named_device(case):
    preset, overrides = CASES[case]
    # Two re-plans of the task allocation (period 20 s), then an automatic reset.
    overrides = {**overrides, "episode.max_steps": 45}
    env = samarl.make_env(preset, num_envs=3, seed=0, autoreset=True, overrides=overrides)
    gen = torch.Generator().manual_seed(0)
    actions = torch.rand(50, 3, env.n_agents, 3, generator=gen) * 2 - 1
    scripted = ScriptedController.for_env(env)
    ended = 0
    with DevicelessTensors() as mode:
        result = env.reset(seed=1)
        for i, a in enumerate(actions):  # random actions and the scripted controller's in turn
            result = env.step(a if i % 2 else scripted(result.obs))
            ended += "episode" in result.info
    assert ended == 1, "the episodes should have ended and restarted once"
    assert not mode.found, f"tensors made without a device while stepping: {sorted(mode.found)}"


def test_the_check_sees_a_deviceless_tensor():
    with DevicelessTensors() as mode:
        torch.zeros(3, device="cpu")
        torch.as_tensor(2.0)  # a 0-d number: exempt
        torch.as_tensor(torch.ones(2, device="cpu"))  # keeps its input's device
        torch.as_tensor(np.arange(3))
    assert [name for name, _ in mode.found] == ["as_tensor"]
