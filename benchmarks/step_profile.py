"""Where samarl's step spends its time: samarl's own functions by cumulative time (the stages of
a step), every function by own time (cProfile), and the torch operators by self CPU time
(torch.profiler), as markdown tables.

    python benchmarks/env_throughput.py --profile --presets 12v4-calm --batch-sizes 1024 --steps 20
"""

from __future__ import annotations

import cProfile
import io
import pstats
from pathlib import Path

import torch

from benchmarks.common import format_table, time_steps, warm_up


def profile(
    preset: str, num_envs: int, steps: int, top: int = 15, seed: int = 0, network: str | None = None, start: int = 3
) -> str:
    """Where samarl's step spends its time, `top` rows of each, as markdown: samarl's own
    functions by cumulative time (the stages of a step), every function by own time (cProfile),
    and the torch operators by self CPU time (torch.profiler). `network`: as in `samarl_stepper`;
    `start`: the steps taken before the profiled ones (the warm-up)."""
    from benchmarks.env_throughput import samarl_stepper  # env_throughput imports this module

    stepper, _ = samarl_stepper(preset, num_envs, seed, network)
    warm_up(stepper.step, start)
    prof = cProfile.Profile()
    prof.enable()
    seconds = time_steps(stepper.step, steps)
    prof.disable()
    stats = pstats.Stats(prof, stream=io.StringIO()).stats  # (path, line, name) -> (cc, ncalls, own, cum, callers)
    total = sum(own for _, _, own, _, _ in stats.values())

    def rows(items):
        return [
            [
                _where(key),
                _per_step(ncalls, steps),
                f"{1000 * own / steps:.1f}",
                f"{100 * own / total:.1f}",
                f"{1000 * cum / steps:.1f}",
                f"{100 * cum / total:.1f}",
            ]
            for key, (_, ncalls, own, cum, _) in items
        ]

    headers = ["calls/step", "own ms/step", "own %", "cum ms/step", "cum %"]
    ours = [kv for kv in stats.items() if "samarl" in Path(kv[0][0]).parts]
    stages = sorted(ours, key=lambda kv: kv[1][3], reverse=True)[:top]
    by_own = sorted(stats.items(), key=lambda kv: kv[1][2], reverse=True)[:top]

    with torch.profiler.profile(activities=[torch.profiler.ProfilerActivity.CPU]) as tprof:
        time_steps(stepper.step, steps)
    events = sorted(tprof.key_averages(), key=lambda e: e.self_cpu_time_total, reverse=True)
    total_us = sum(e.self_cpu_time_total for e in events)
    op_rows = [
        [
            e.key,
            _per_step(e.count, steps),
            f"{e.self_cpu_time_total / 1000 / steps:.1f}",
            f"{100 * e.self_cpu_time_total / total_us:.1f}",
        ]
        for e in events[:top]
    ]
    return "\n\n".join(
        [
            f"samarl `{preset}` over the {network or 'acoustic'} network, B = {num_envs}, {torch.get_num_threads()} threads: "
            f"{1000 * seconds / steps:.0f} ms per step under cProfile ({steps} steps from step {start})",
            format_table(["samarl function (by cumulative time)"] + headers, rows(stages), True),
            format_table(["function (by own time)"] + headers, rows(by_own), True),
            format_table(["torch operator (by self CPU time)", "calls/step", "ms/step", "%"], op_rows, True),
        ]
    )


def _per_step(count: int, steps: int) -> str:
    return f"{count / steps:.0f}" if count >= steps else f"{count / steps:.2f}"


def _where(key: tuple[str, int, str]) -> str:
    path, line, name = key
    return name if path == "~" else f"{_short(path)}:{line} {name}"


def _short(path: str) -> str:
    """A source path from the package or library name on, without the machine's folders."""
    parts = Path(path).parts
    for anchor in ("samarl", "torch", "numpy", "scipy"):
        if anchor in parts:
            return "/".join(parts[len(parts) - 1 - parts[::-1].index(anchor) :])
    return Path(path).name
