"""What the acoustic beacon network costs: environment steps per second with `network.kind =
acoustic` against `ideal`, per preset and batch size, side by side in one run.

    python benchmarks/network_cost.py --markdown

Both kinds of one (preset, B) are built with the same seed, stepped with the same pre-drawn
actions under auto-reset, and timed in turns (`--repeats` times, the median reported), so the
ratio compares like with like on a loaded machine. Each measurement warms up first (the first
steps allocate), then times whole beacon cycles of the preset (the packets of a cycle are sent
in a few of its steps), enough for about `--target-s` seconds and at least one cycle while one
fits in `--max-s`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

if __package__ in (None, ""):  # run as a script: make the `benchmarks` folder importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import samarl
from benchmarks.common import (
    format_table,
    machine_info,
    median,
    set_threads,
    steps_for,
    time_steps,
    warm_up,
    write_json,
)

KINDS = ("ideal", "acoustic")


def stepper(preset: str, kind: str, num_envs: int, seed: int, n_actions: int = 8):
    """A callable stepping one environment of `kind` with cycled pre-drawn actions."""
    env = samarl.make_env(preset, num_envs=num_envs, seed=seed, autoreset=True, overrides={"network.kind": kind})
    env.reset()
    gen = torch.Generator().manual_seed(seed)
    actions = [torch.rand(num_envs, env.n_agents, 3, generator=gen) * 2 - 1 for _ in range(n_actions)]
    count = [0]

    def step() -> None:
        env.step(actions[count[0] % n_actions])
        count[0] += 1

    return env, step


def measure(preset: str, num_envs: int, args) -> dict[str, float]:
    """Median steps per second of both kinds at one (preset, B)."""
    steppers = {kind: stepper(preset, kind, num_envs, args.seed) for kind in KINDS}
    cycle = round(samarl.load_config(preset).network.schedule.cycle_s)
    per_step = max(warm_up(step, args.warmup, args.max_s) for _, step in steppers.values())
    steps = steps_for(per_step, args.target_s, args.min_steps, args.max_s, multiple_of=cycle)
    seconds: dict[str, list[float]] = {kind: [] for kind in KINDS}
    for _ in range(args.repeats):
        for kind, (_, step) in steppers.items():
            seconds[kind].append(time_steps(step, steps))
    rate = {kind: steps / median(s) for kind, s in seconds.items()}
    return {
        "preset": preset,
        "num_envs": num_envs,
        "steps": steps,
        **{f"{k}_steps_per_s": v for k, v in rate.items()},
        "ratio": rate["acoustic"] / rate["ideal"],
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--presets", nargs="+", default=["4v2-calm", "12v4-calm", "48v16-calm"])
    p.add_argument("--batch-sizes", nargs="+", type=int, default=[16, 256, 1024])
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--warmup", type=int, default=3)
    p.add_argument("--target-s", type=float, default=2.0)
    p.add_argument("--max-s", type=float, default=60.0)
    p.add_argument("--min-steps", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--markdown", action="store_true")
    p.add_argument("--json", help="write the results and the machine description to this file")
    args = p.parse_args(argv)
    set_threads(args.threads)
    rows, results = [], []
    for preset in args.presets:
        for num_envs in args.batch_sizes:
            r = measure(preset, num_envs, args)
            results.append(r)
            rows.append(
                [
                    preset,
                    str(num_envs),
                    str(r["steps"]),
                    f"{r['ideal_steps_per_s']:.2f}",
                    f"{r['acoustic_steps_per_s']:.2f}",
                    f"{r['ratio']:.2f}",
                ]
            )
            print(
                f"{preset} B={num_envs}: ideal {r['ideal_steps_per_s']:.2f}, acoustic {r['acoustic_steps_per_s']:.2f} "
                f"steps/s, ratio {r['ratio']:.2f}",
                file=sys.stderr,
                flush=True,
            )
    headers = ["preset", "B", "timed steps", "ideal steps/s", "acoustic steps/s", "acoustic / ideal"]
    print(format_table(headers, rows, markdown=args.markdown))
    info = machine_info()
    print(
        f"\n{info['cpu']}, {info['nproc']} cores, torch {info['torch']}, {info['threads']} thread(s), "
        f"load average {info['load_average']}, {info['date']}"
    )
    if args.json:
        write_json(args.json, {"machine": info, "results": results})
    return 0


if __name__ == "__main__":
    sys.exit(main())
