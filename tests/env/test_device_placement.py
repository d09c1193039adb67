"""Every tensor the environment makes while it runs names its device.

A tensor made without a device lands on the CPU. On a CPU run nothing notices; on a GPU run it
fails as soon as it meets the batch, or costs a host-to-device copy every step. Without a GPU
the mistake can still be seen where it is made: while `reset` and `step` run (and the scripted
controller), no factory call of the package may make a tensor with a dimension without naming
its device (`deviceless_tensors`, tests/conftest.py).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

import samarl
from samarl.comms.network import cluster_of_agents
from samarl.env.config import load_config
from samarl.env.scripted import ScriptedController

CASES = {
    "acoustic, obstacles, passive sonar": ("12v4-interfered", {}),
    "ideal network": ("12v4-interfered", {"network.kind": "ideal"}),
    "ALOHA": ("4v2-calm", {"network.schedule.mac": "aloha"}),
    "faults (per-world Hungarian)": ("6v3-interfered", {"episode.failed_auvs": [1], "episode.fail_at_step": 5}),
}


@pytest.mark.parametrize("case", list(CASES))
def test_reset_and_step_make_every_tensor_on_a_named_device(case, deviceless_tensors):
    preset, overrides = CASES[case]
    # Two re-plans of the task allocation (period 20 s), then an automatic reset.
    overrides = {**overrides, "episode.max_steps": 45}
    env = samarl.make_env(preset, num_envs=3, seed=0, autoreset=True, overrides=overrides)
    gen = torch.Generator().manual_seed(0)
    actions = torch.rand(50, 3, env.n_agents, 3, generator=gen) * 2 - 1
    scripted = ScriptedController.for_env(env)
    ended = 0
    with deviceless_tensors() as mode:
        result = env.reset(seed=1)
        for i, a in enumerate(actions):  # random actions and the scripted controller's in turn
            result = env.step(a if i % 2 else scripted(result.obs))
            ended += "episode" in result.info
    assert ended == 1, "the episodes should have ended and restarted once"
    assert not mode.found, f"tensors made without a device while stepping: {sorted(mode.found)}"


def test_the_check_sees_the_packages_deviceless_tensors_only(deviceless_tensors):
    network = load_config("12v4-calm").network
    with deviceless_tensors() as mode:
        cluster_of_agents(12, network)  # builds its table on the CPU (the caller moves it)
        torch.as_tensor(np.arange(3))  # the test's own: not the package's
        torch.as_tensor(2.0)
    assert [(name, where.split(":")[0]) for name, where in mode.found] == [("arange", "comms/network.py")]
