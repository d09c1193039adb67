"""Soak: does one long-lived process that steps the environment keep its memory?

    python benchmarks/soak.py                                  # 12v4-calm, B = 1024, 100,000 batched steps
    python benchmarks/soak.py --steps 3000 --json out/soak.json   # a shorter soak

One process steps `--preset` at B = `--num-envs` worlds with auto-reset (ended episodes reset in
place, as in training) under uniform random actions drawn from a seeded generator, and samples its
resident memory (VmRSS of /proc/self/status) every `--sample-every` batched steps. The first
`--warmup` steps fill the caches and the allocator's pools; the growth is the last sample over the
first sample after warm-up. The goal: no more than `--limit` (5 %) growth, which a leak of a few
bytes per step or a list that grows with the episodes would break over 100,000 steps. The exit
status is 1 when the growth passes the limit, so the soak can gate a release; nothing in the test
suite runs it at full length.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any, Sequence

import torch

if __package__ in (None, ""):  # run as a script: make the `benchmarks` folder importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import samarl
from benchmarks.common import command_line, machine_info, set_threads, write_json


def resident_mib() -> float:
    """This process's resident memory [MiB] (Linux: VmRSS)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise OSError("no VmRSS in /proc/self/status: the soak needs Linux")


def soak(preset: str, num_envs: int, steps: int, warmup: int, sample_every: int, seed: int = 0) -> dict[str, Any]:
    env = samarl.make_env(preset, num_envs=num_envs, seed=seed, autoreset=True)
    env.reset()
    gen = torch.Generator().manual_seed(seed)
    shape = (num_envs, env.n_agents, 3)
    samples: list[dict[str, float]] = []
    episodes = 0
    start = time.perf_counter()
    for t in range(1, steps + 1):
        result = env.step(torch.rand(shape, generator=gen) * 2.0 - 1.0)
        episodes += int(result.done.sum())
        if t % sample_every == 0 or t == steps:
            samples.append(
                {"step": t, "rss_mib": resident_mib(), "episodes": episodes, "wall_s": time.perf_counter() - start}
            )
    after_warmup = next((s for s in samples if s["step"] >= warmup), samples[0])
    growth = samples[-1]["rss_mib"] / after_warmup["rss_mib"] - 1.0
    return {
        "samples": samples,
        "rss_after_warmup_mib": after_warmup["rss_mib"],
        "rss_end_mib": samples[-1]["rss_mib"],
        "growth": growth,
        "episodes": episodes,
        "wall_s": samples[-1]["wall_s"],
    }


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="12v4-calm")
    p.add_argument("--num-envs", type=int, default=1024)
    p.add_argument("--steps", type=int, default=100_000, help="batched steps")
    p.add_argument("--warmup", type=int, default=None, help="steps before the reference sample (default: 10 %)")
    p.add_argument("--sample-every", type=int, default=None, help="steps between samples (default: 1 %)")
    p.add_argument("--limit", type=float, default=0.05, help="allowed growth after warm-up (default 0.05)")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--json", help="write the samples and the verdict here")
    args = p.parse_args(argv)
    if args.steps < 2 or args.num_envs < 1:
        raise SystemExit("--steps must be at least 2 and --num-envs at least 1")
    set_threads(args.threads)
    warmup = args.warmup if args.warmup is not None else max(1, args.steps // 10)
    every = args.sample_every if args.sample_every is not None else max(1, args.steps // 100)
    out = soak(args.preset, args.num_envs, args.steps, warmup, every)
    ok = out["growth"] <= args.limit
    print(
        f"{args.preset}, B = {args.num_envs}, {args.steps:,} batched steps ({out['episodes']:,} episodes ended) in "
        f"{out['wall_s'] / 60:.1f} min: resident memory {out['rss_after_warmup_mib']:.0f} MiB after {warmup:,} steps, "
        f"{out['rss_end_mib']:.0f} MiB at the end, growth {100 * out['growth']:+.2f} % "
        f"(limit {100 * args.limit:.0f} %): {'within' if ok else 'PAST THE LIMIT'}"
    )
    if args.json:
        write_json(
            args.json,
            {
                "command": command_line("soak.py", argv),
                "machine": machine_info(("torch",)),
                "preset": args.preset,
                "num_envs": args.num_envs,
                "steps": args.steps,
                "warmup": warmup,
                "limit": args.limit,
                "within_limit": ok,
                **out,
            },
        )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
