"""Timing helpers shared by the benchmarks: threads, warm-up, timed repeats, tables, JSON.

A benchmark hands these a `step` callable (one step of the thing measured, its inputs prepared
beforehand) and gets back wall-clock seconds; the benchmark itself decides what a step means.
"""

from __future__ import annotations

import datetime
import importlib.metadata
import math
import os
import platform
import statistics
import sys
import time
from pathlib import Path
from typing import Any, Callable, Sequence

import torch

from samarl.experiments.runs import write_json_atomic


def set_threads(threads: int) -> int:
    """Fix torch's intra-op thread count, so a result says which count produced it."""
    if threads < 1:
        raise ValueError(f"threads={threads} must be at least 1")
    torch.set_num_threads(threads)
    return torch.get_num_threads()


def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo (Linux), else what `platform` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def load_average() -> tuple[float, float, float] | None:
    """The 1, 5 and 15 minute load averages: above the core count, other processes compete."""
    try:
        return tuple(round(x, 2) for x in os.getloadavg())
    except OSError:
        return None


def machine_info(packages: Sequence[str] = ()) -> dict[str, Any]:
    """What a reader needs to compare a timing with their own: cores, CPU, threads, load, and
    the versions of torch and of `packages`."""
    versions = {}
    for name in packages:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = None
    return {
        "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "nproc": os.cpu_count(),
        "cpu": cpu_model(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "versions": versions,
        "threads": torch.get_num_threads(),
        "load_average": load_average(),
    }


def warm_up(step: Callable[[], None], n_steps: int, max_s: float = float("inf")) -> float:
    """Run up to `n_steps` steps that do not count (first-call allocations, caches, lazy set-up),
    fewer once `max_s` seconds have passed, at least one; return the median seconds of one
    step, to size the timed runs."""
    seconds: list[float] = []
    while len(seconds) < max(1, n_steps) and sum(seconds) < max_s:
        start = time.perf_counter()
        step()
        seconds.append(time.perf_counter() - start)
    return statistics.median(seconds)


def steps_for(seconds_per_step: float, target_s: float, min_steps: int, max_s: float, multiple_of: int = 1) -> int:
    """How many steps a timed run takes: enough for `target_s` seconds, a whole multiple of
    `multiple_of` (a simulator's periodic work is then counted at its true rate), at least
    `min_steps`, and no more than `max_s` seconds where that leaves `min_steps`."""
    steps = math.ceil(target_s / max(seconds_per_step, 1e-9))
    steps = multiple_of * math.ceil(steps / multiple_of)
    if steps * seconds_per_step > max_s:
        steps = multiple_of * math.floor(max_s / seconds_per_step / multiple_of) or math.floor(max_s / seconds_per_step)
    return max(min_steps, steps)


def time_steps(step: Callable[[], None], n_steps: int) -> float:
    """Wall-clock seconds of `n_steps` consecutive steps."""
    start = time.perf_counter()
    for _ in range(n_steps):
        step()
    return time.perf_counter() - start


def median(values: Sequence[float]) -> float:
    return statistics.median(values)


def format_table(headers: Sequence[str], rows: Sequence[Sequence[str]], markdown: bool = False) -> str:
    """Columns padded to their widest cell, numbers right-aligned; as a markdown table with
    `markdown`, else plain text for the terminal."""
    cells = [list(headers)] + [list(r) for r in rows]
    widths = [max(len(row[i]) for row in cells) for i in range(len(headers))]
    numeric = [all(_is_number(row[i]) for row in cells[1:]) and len(cells) > 1 for i in range(len(headers))]

    def line(row: Sequence[str]) -> str:
        padded = [c.rjust(w) if num else c.ljust(w) for c, w, num in zip(row, widths, numeric)]
        return "| " + " | ".join(padded) + " |" if markdown else "  ".join(padded).rstrip()

    out = [line(cells[0])]
    if markdown:
        rule = ["-" * (w + 1) + ":" if num else "-" * (w + 2) for w, num in zip(widths, numeric)]
        out.append("|" + "|".join(rule) + "|")
    else:
        out.append("  ".join("-" * w for w in widths))
    out += [line(r) for r in cells[1:]]
    return "\n".join(out)


def _is_number(cell: str) -> bool:
    try:
        float(cell.replace(",", "").rstrip("x×"))
        return True
    except ValueError:
        return cell in ("—", "-", "")


def command_line(script: str, argv: Sequence[str] | None) -> str:
    """The command that ran, for the JSON record: `python benchmarks/SCRIPT ARGS`."""
    return ("python benchmarks/" + script + " " + " ".join(argv if argv is not None else sys.argv[1:])).strip()


def write_json(path: str | Path, payload: dict[str, Any]) -> None:
    """Write `payload` as strict JSON atomically (the package's `write_json_atomic`: a killed run
    leaves the old file or the new one, whole), creating its folder."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(path, payload)
