"""Checkpoint size: what an off-policy algorithm's checkpoint holds, and what it would without care.

    python benchmarks/checkpoint_size.py                    # MATD3 on 4v2-calm, 40,000 stored rows
    python benchmarks/checkpoint_size.py --rows 4000 --json out/checkpoint_size.json

Fills MATD3's replay buffer (capacity from its config, 1,000,000 by default) with `--rows`
transitions of 16 worlds under seeded uniform random actions (no updates: the size does not depend
on what was learned), then writes three files and reports their sizes: the buffer's filled rows as
slices of its storage passed straight to `torch.save` (which writes every view's whole storage: what
the checkpoints did before `samarl.checkpoint` copied views), the same rows copied, and the
algorithm's whole `state_dict` through `samarl.checkpoint.save` (next_* fields shared with later
rows, integers narrowed). The last file is loaded back and every stored field compared.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path
from typing import Sequence

import torch

if __package__ in (None, ""):  # run as a script: make the `benchmarks` folder importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import samarl
from benchmarks.common import command_line, machine_info, write_json
from samarl import checkpoint
from samarl.algos.registry import make_algorithm

NUM_ENVS = 16


def main(argv: Sequence[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="4v2-calm")
    p.add_argument("--rows", type=int, default=40_000, help="transitions stored (a multiple of 16)")
    p.add_argument("--capacity", type=int, help="replay capacity (default: MATD3's buffer_size, 1,000,000)")
    p.add_argument("--json", help="write the sizes here")
    args = p.parse_args(argv)
    if args.rows < NUM_ENVS or args.rows % NUM_ENVS:
        raise SystemExit(f"--rows must be a positive multiple of {NUM_ENVS}")
    torch.set_num_threads(1)
    env = samarl.make_env(args.preset, num_envs=NUM_ENVS, seed=0, autoreset=True)
    overrides = {} if args.capacity is None else {"buffer_size": args.capacity}
    algo = make_algorithm("matd3", env.spec, overrides)
    gen = torch.Generator().manual_seed(0)
    before = env.reset()
    for _ in range(args.rows // NUM_ENVS):
        actions = torch.rand(NUM_ENVS, env.n_agents, 3, generator=gen) * 2 - 1
        after = env.step(actions)
        algo.record(before, actions, after)
        before = after
    buf = algo.buffer
    sizes = {}
    with tempfile.TemporaryDirectory() as tmp:
        views = {name: t[: buf.size] for name, t in buf.storage.items()}
        files = {
            "views of the filled rows, torch.save": lambda path: torch.save(views, path),
            "the filled rows copied, torch.save": lambda path: torch.save(
                {k: v.clone() for k, v in views.items()}, path
            ),
            "the algorithm's state_dict, samarl.checkpoint.save": lambda path: checkpoint.save(
                {"algo": algo.state_dict()}, path
            ),
        }
        for k, (label, write) in enumerate(files.items()):
            path = os.path.join(tmp, f"{k}.pt")
            write(path)
            sizes[label] = os.path.getsize(path) / 2**20
        copy = make_algorithm("matd3", env.spec, overrides)
        copy.load_state_dict(checkpoint.load(path)["algo"])
        exact = all(torch.equal(t[: buf.size], copy.buffer.storage[n][: buf.size]) for n, t in buf.storage.items())
    print(f"MATD3 on {args.preset}: {buf.size:,} rows in a buffer of capacity {buf.capacity:,}")
    for label, mib in sizes.items():
        print(f"  {label}: {mib:,.1f} MiB")
    print(f"  loaded back exactly: {exact}")
    result = {
        "command": command_line("checkpoint_size.py", argv),
        "machine": machine_info(("torch",)),
        "preset": args.preset,
        "rows": buf.size,
        "capacity": buf.capacity,
        "mib": sizes,
        "exact": exact,
    }
    if args.json:
        write_json(args.json, result)
    return result


if __name__ == "__main__":
    main()
