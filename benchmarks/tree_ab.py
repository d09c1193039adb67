"""Time samarl's step as committed at REV against the working tree, in alternating processes.

    python benchmarks/tree_ab.py --before 0d75792                       # 12v4-calm, B = 1024, ideal network
    python benchmarks/tree_ab.py --before HEAD~3 --network acoustic --rounds 3

REV is checked out into a temporary `git worktree`. Each round runs one process per tree, the
before tree first: it builds `make_env(preset, num_envs=B, autoreset=True)` (one torch thread),
steps `--skip` steps with seeded random actions (to the late part of an episode, where random
actions keep most AUVs in contact with a wall), then times `--blocks` blocks of 10 steps and
prints each block's median. The table gives, per tree, the minimum, 10th and 25th percentiles
and the median of all block medians. On a shared machine a slow spell of a few seconds lifts
whichever tree runs then, so the low percentiles say more about the code than the median; the
deterministic measure of a change is `step_traffic.py` (operators and bytes), and whether it
changed results is `step_identity.py`.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Sequence

if __package__ in (None, ""):  # run as a script: make the `benchmarks` folder importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.common import command_line, format_table, machine_info, write_json

REPO = Path(__file__).resolve().parents[1]

# The timing process is written against `make_env` alone (not `env_throughput`'s helpers), so that it
# runs the same on any older commit's `src`.
_CHILD = """
import json, statistics, sys, time, torch, samarl
preset, num_envs, network, skip, blocks = sys.argv[1], int(sys.argv[2]), sys.argv[3], int(sys.argv[4]), int(sys.argv[5])
torch.set_num_threads(1)
overrides = {"network.kind": network} if network != "acoustic" else {}
env = samarl.make_env(preset, num_envs=num_envs, seed=0, autoreset=True, overrides=overrides)
env.reset(seed=0)
pool = torch.rand(16, num_envs, env.n_agents, 3, generator=torch.Generator().manual_seed(0)) * 2 - 1
for i in range(skip):
    env.step(pool[i % 16])
medians = []
for b in range(blocks):
    ms = []
    for i in range(10):
        start = time.perf_counter()
        env.step(pool[(skip + 10 * b + i) % 16])
        ms.append((time.perf_counter() - start) * 1e3)
    medians.append(statistics.median(ms))
print(json.dumps(medians))
"""


def block_medians(src: Path, preset: str, num_envs: int, network: str, skip: int, blocks: int) -> list[float]:
    """One process with `src` first on the path: the median ms of each block of 10 steps."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(src), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)}
    out = subprocess.run(
        [sys.executable, "-c", _CHILD, preset, str(num_envs), network, str(skip), str(blocks)],
        env=env,
        capture_output=True,
        text=True,
    )
    if out.returncode != 0:
        raise RuntimeError(f"the timing process for {src} failed:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def summary(values: list[float]) -> dict[str, float]:
    v = sorted(values)
    return {"min": v[0], "p10": v[len(v) // 10], "p25": v[len(v) // 4], "median": statistics.median(v), "n": len(v)}


def compare(before: str, preset: str, num_envs: int, network: str, rounds: int, skip: int, blocks: int) -> dict:
    """Block medians of the tree at `before` and of the working tree, `rounds` alternations."""
    with tempfile.TemporaryDirectory() as tmp:
        tree = Path(tmp) / "before"
        subprocess.run(
            ["git", "-C", str(REPO), "worktree", "add", "--detach", str(tree), before],
            check=True,
            capture_output=True,
            text=True,
        )
        try:
            times = {"before": [], "after": []}
            for _ in range(rounds):
                times["before"] += block_medians(tree / "src", preset, num_envs, network, skip, blocks)
                times["after"] += block_medians(REPO / "src", preset, num_envs, network, skip, blocks)
        finally:
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(tree)], capture_output=True)
    return {"times_ms": times, "summary": {k: summary(v) for k, v in times.items()}}


def table(result: dict, before: str, markdown: bool = False) -> str:
    s = result["summary"]
    rows = [
        [name, *(f"{s[key][q]:.1f}" for q in ("min", "p10", "p25", "median")), str(s[key]["n"])]
        for key, name in (("before", before), ("after", "working tree"))
    ]
    rows.append(
        ["after / before", *(f"{s['after'][q] / s['before'][q]:.2f}" for q in ("min", "p10", "p25", "median")), ""]
    )
    return format_table(["tree", "min ms", "p10 ms", "p25 ms", "median ms", "blocks"], rows, markdown)


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--before", required=True, help="the commit to compare the working tree with")
    p.add_argument("--preset", default="12v4-calm", help="samarl preset (default 12v4-calm)")
    p.add_argument("--num-envs", type=int, default=1024, help="batch size B (default 1024)")
    p.add_argument("--network", choices=("acoustic", "ideal"), default="ideal", help="the network (default ideal)")
    p.add_argument("--rounds", type=int, default=4, help="alternations of the two trees (default 4)")
    p.add_argument("--skip", type=int, default=100, help="steps before timing (default 100)")
    p.add_argument("--blocks", type=int, default=8, help="timed blocks of 10 steps per process (default 8)")
    p.add_argument("--markdown", action="store_true", help="print the table as markdown")
    p.add_argument("--json", type=Path, metavar="PATH", help="write every block median, the command and the machine")
    args = p.parse_args(argv)
    if min(args.num_envs, args.rounds, args.blocks) < 1 or args.skip < 0:
        p.error(
            f"--num-envs {args.num_envs}, --rounds {args.rounds}, --blocks {args.blocks} must be at least 1 "
            f"and --skip {args.skip} at least 0"
        )
    return args


def main(argv: Sequence[str] | None = None) -> dict:
    args = parse_args(argv)
    machine = machine_info(packages=("samarl",))
    print(
        f"{machine['cpu']}, {machine['nproc']} cores, load average {machine['load_average']}; {args.preset}, "
        f"B = {args.num_envs}, {args.network} network, {args.before} against the working tree",
        flush=True,
    )
    result = compare(args.before, args.preset, args.num_envs, args.network, args.rounds, args.skip, args.blocks)
    print(table(result, args.before, markdown=args.markdown))
    if args.json:
        write_json(args.json, {"command": command_line("tree_ab.py", argv), "machine": machine, **result})
    return result


if __name__ == "__main__":
    main()
