"""A reference episode of MPE2's simple_spread, recorded with mpe2 1.1.1 (`simple_spread_v3`), for
the check that the installed mpe2 steps the same task (`samarl.env.mpe`, "mpe2 versions").

Record it again (needs only numpy and the mpe2 to record with):

    python tests/algos/mpe_reference.py simple_spread_v3 tests/algos/data/simple_spread_v3_mpe2_1.1.1.json
"""

from __future__ import annotations

import json
import sys
from typing import Any

import numpy as np

SEED, ACTION_SEED, N, CYCLES, LOCAL_RATIO = 7, 0, 3, 25, 0.5


def episode(module: Any) -> dict[str, Any]:
    """One whole episode of `module.parallel_env(N=3, max_cycles=25, continuous_actions=True,
    local_ratio=0.5)` from reset(seed=7) under uniform random actions in [0, 1]^5 (numpy
    default_rng(0)): the observations, rewards, terminations and truncations of every step, and
    the final state."""
    env = module.parallel_env(N=N, max_cycles=CYCLES, continuous_actions=True, local_ratio=LOCAL_RATIO)
    obs, _ = env.reset(seed=SEED)
    names = list(env.possible_agents)
    rng = np.random.default_rng(ACTION_SEED)
    steps = [{"obs": [obs[a].tolist() for a in names]}]
    while env.agents:
        actions = {a: rng.random(5).astype(np.float32) for a in env.agents}
        obs, rew, term, trunc, _ = env.step(actions)
        steps.append(
            {
                "obs": [obs[a].tolist() for a in names],
                "reward": [float(rew[a]) for a in names],
                "terminated": [bool(term[a]) for a in names],
                "truncated": [bool(trunc[a]) for a in names],
            }
        )
    return {"steps": steps, "state": env.state().tolist()}


if __name__ == "__main__":
    import importlib

    import mpe2

    module_name, path = sys.argv[1:3]
    spread = importlib.import_module(f"mpe2.{module_name}")
    record = {"mpe2": mpe2.__version__, "module": spread.__name__, **episode(spread)}
    with open(path, "w") as f:
        json.dump(record, f)
