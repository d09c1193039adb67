"""What a second core adds on this machine: samarl's step in one process alone, and in two
independent processes at once.

    python benchmarks/core_scaling.py                                  # 12v4-calm, B = 512 each, ideal network
    python benchmarks/core_scaling.py --network acoustic --num-envs 256 --rounds 5

Each process builds its own `TrackingEnv` of `--num-envs` worlds (one torch thread), warms up,
and steps for `--seconds` seconds from a wall-clock instant agreed beforehand, so the two of a
pair run at the same time. A round times one process alone, then two together; the table gives
the milliseconds per step of each and the throughput of the pair over the one (2.0 = the
second core doubles it). The processes share nothing and never wait for each other, so this is
the most that splitting a batch across two processes (`make_env(..., workers=2)`, which also
copies results and synchronises once per step) can gain here. docs/performance.md has the results.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Sequence

if __package__ in (None, ""):  # run as a script: make the `benchmarks` folder importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.common import command_line, format_table, load_average, machine_info, write_json

_START_MARGIN_S = 3.0  # after the slower of a pair has built and warmed up its environment


def _child(preset: str, num_envs: int, network: str, seconds: float, seed: int) -> None:
    """One process: build `env_throughput`'s samarl stepper (its environment and its actions), warm
    up, report ready, read the start instant from stdin, wait for it, step, print ms/step."""
    import torch

    from benchmarks.env_throughput import samarl_stepper

    torch.set_num_threads(1)
    stepper, _ = samarl_stepper(preset, num_envs, seed, network=None if network == "acoustic" else network)
    for _ in range(20):
        stepper.step()
    print("ready", flush=True)
    # The parent sends one whole line; a pipe hands it over complete, which a file polled for
    # existence does not (a reader can find it created and still empty).
    start = float(sys.stdin.readline())
    while time.time() < start:
        time.sleep(0.0005)
    begin, steps = time.perf_counter(), 0
    while time.perf_counter() - begin < seconds:
        stepper.step()
        steps += 1
    print(json.dumps({"ms_per_step": (time.perf_counter() - begin) / steps * 1e3, "steps": steps}), flush=True)


def run_together(count: int, preset: str, num_envs: int, network: str, seconds: float, seed: int = 0) -> list[float]:
    """ms per step of each of `count` processes stepping at the same time."""
    procs = [
        subprocess.Popen(
            [sys.executable, __file__, "--child", preset, str(num_envs), network, str(seconds), str(seed + k)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        for k in range(count)
    ]
    try:
        for p in procs:
            if p.stdout.readline().strip() != "ready":
                raise RuntimeError(f"a stepping process failed before it was ready (exit code {p.wait()})")
        start = repr(time.time() + _START_MARGIN_S) + "\n"
        for p in procs:
            p.stdin.write(start)
            p.stdin.flush()
        results = []
        for p in procs:
            out, _ = p.communicate()
            if p.returncode != 0:
                raise RuntimeError(f"a stepping process failed with exit code {p.returncode}")
            results.append(json.loads(out.strip().splitlines()[-1])["ms_per_step"])
        return results
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()


def measure(preset: str, num_envs: int, network: str, seconds: float, rounds: int) -> list[dict]:
    """Per round: one process alone, then two at once."""
    out = []
    for r in range(rounds):
        (alone,) = run_together(1, preset, num_envs, network, seconds, seed=10 * r)
        pair = run_together(2, preset, num_envs, network, seconds, seed=10 * r)
        out.append({"alone_ms": alone, "pair_ms": pair, "speedup": sum(alone / ms for ms in pair)})
    return out


def table(rounds: list[dict], markdown: bool = False) -> str:
    rows = [
        [str(i + 1), f"{r['alone_ms']:.1f}", " / ".join(f"{ms:.1f}" for ms in r["pair_ms"]), f"{r['speedup']:.2f}×"]
        for i, r in enumerate(rounds)
    ]
    speedups = [r["speedup"] for r in rounds]
    rows.append(
        ["median", f"{statistics.median(r['alone_ms'] for r in rounds):.1f}", "", f"{statistics.median(speedups):.2f}×"]
    )
    return format_table(["round", "ms/step alone", "ms/step, two at once", "pair throughput / one"], rows, markdown)


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--preset", default="12v4-calm", help="samarl preset (default 12v4-calm)")
    p.add_argument("--num-envs", type=int, default=512, help="worlds per process (default 512: half of B = 1024)")
    p.add_argument("--network", choices=("acoustic", "ideal"), default="ideal", help="the network (default ideal)")
    p.add_argument("--seconds", type=float, default=8.0, help="timed seconds per process and round (default 8)")
    p.add_argument("--rounds", type=int, default=3, help="rounds of alone-then-pair (default 3)")
    p.add_argument("--markdown", action="store_true", help="print the table as markdown")
    p.add_argument("--json", type=Path, metavar="PATH", help="write the rounds, the command and the machine to PATH")
    args = p.parse_args(argv)
    if args.num_envs < 1 or args.seconds <= 0 or args.rounds < 1:
        p.error(
            f"--num-envs {args.num_envs}, --seconds {args.seconds}, --rounds {args.rounds}: "
            "need at least one world, a positive time and one round"
        )
    return args


def main(argv: Sequence[str] | None = None) -> list[dict]:
    args = parse_args(argv)
    machine = machine_info(packages=("samarl",))
    print(
        f"{machine['cpu']}, {machine['nproc']} cores, torch {machine['torch']}, load average {machine['load_average']}; "
        f"{args.preset}, B = {args.num_envs} per process, {args.network} network",
        flush=True,
    )
    rounds = measure(args.preset, args.num_envs, args.network, args.seconds, args.rounds)
    machine["load_average_after"] = load_average()
    print(table(rounds, markdown=args.markdown))
    if args.json:
        write_json(
            args.json,
            {
                "command": command_line("core_scaling.py", argv),
                "machine": machine,
                "settings": {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()},
                "rounds": rounds,
            },
        )
    return rounds


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        _child(sys.argv[2], int(sys.argv[3]), sys.argv[4], float(sys.argv[5]), int(sys.argv[6]))
    else:
        main()
