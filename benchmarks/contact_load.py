"""How many vehicles touch something at each step under the throughput benchmark's actions.

    python benchmarks/contact_load.py --preset 12v4-calm --num-envs 1024 --every 25

`env_throughput.py` steps samarl with uniform random actions in [-1, 1], which drive the AUVs into
the walls, the seafloor and the obstacles as an episode goes on, so the collision handling of its
later steps works on most worlds. This prints, every `--every` steps of one episode, the worlds
with a contact of each kind (hull, obstacle, seafloor, wall, any) and the vehicles in contact, so
the cost of those steps can be read in context (docs/performance.md).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

if __package__ in (None, ""):  # run as a script: make the `benchmarks` folder importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import samarl
from benchmarks.env_throughput import ACTION_POOL, action_pool

KINDS = ("auv", "obstacle", "seafloor", "wall")


def contact_counts(preset: str, num_envs: int, steps: int, every: int, seed: int = 0) -> list[dict[str, int]]:
    """One row per `every` steps: the step, the worlds with each kind of contact, with any, and
    the vehicles with any (the step's `info["collisions"]`, found before they are resolved)."""
    env = samarl.make_env(preset, num_envs=num_envs, device="cpu", seed=seed, overrides={"network.kind": "ideal"})
    env.reset(seed=seed)
    pool = action_pool(num_envs, env.n_agents, seed)  # the actions env_throughput times samarl with
    rows = []
    for i in range(steps):
        hits = env.step(pool[i % ACTION_POOL]).info["collisions"]
        if i % every == 0:
            row = {"step": i, **{k: int(hits[k].any(-1).sum()) for k in KINDS}}
            row.update(any=int(hits["any"].any(-1).sum()), vehicles=int(hits["any"].sum()))
            rows.append(row)
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--preset", default="12v4-calm")
    p.add_argument("--num-envs", type=int, default=1024)
    p.add_argument("--steps", type=int, default=400, help="steps of the episode (default: 400, the preset's length)")
    p.add_argument("--every", type=int, default=25)
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    rows = contact_counts(args.preset, args.num_envs, args.steps, args.every)
    n = args.num_envs
    print(f"{args.preset}, B = {n}: worlds with a contact of each kind, and vehicles in contact")
    print(f"{'step':>5} {'hull':>6} {'obstacle':>8} {'seafloor':>8} {'wall':>6} {'any':>6} {'vehicles':>9}")
    for r in rows:
        print(
            f"{r['step']:>5} {r['auv']:>6} {r['obstacle']:>8} {r['seafloor']:>8} {r['wall']:>6} {r['any']:>6} {r['vehicles']:>9}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
