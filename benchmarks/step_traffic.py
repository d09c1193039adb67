"""What one environment step moves through memory: torch operators and the bytes they touch, by stage.

    python benchmarks/step_traffic.py                                   # 12v4-calm, B = 1024, acoustic
    python benchmarks/step_traffic.py --network ideal --from 150 --top 25
    python benchmarks/step_traffic.py --bandwidth                       # what a byte costs by operand size

Timings on a shared machine move by ±20 % from run to run (docs/performance.md), which hides a
change worth a millisecond; these counts do not move: for the same preset, batch, seed and
steps they are the same on every run, so a change to the step can be judged by them exactly.
At B = 1024 the step's operands are larger than a core's L2 cache, so its time follows the bytes
(docs/performance-history.md, "Since `325761c`: fewer bytes per step").

Every aten operator the step runs is counted (a `TorchDispatchMode`), except those that only
make a view. Its bytes are those of its tensor operands and results, each counted once at the
size of the memory it spans (an expanded view counts its storage, a slice only itself), and the
source of an indexing operator (`index_select`, `gather`, `index`, `take`) at the size of what it
picks. Bytes are attributed to the innermost samarl function on the Python stack (`module:function`),
outside `world/tensorops.py`, whose helpers are charged to their caller.

`--bandwidth` times one elementwise product `a * b` (fresh result) and `torch.mul(a, b, out=o)`
at operand sizes from a [B, N] row of the step (12,288 floats) to a [6, 6, B, N] covariance
(442,368) and beyond, on one thread, and prints the bytes moved per second: where the operands
and result stop fitting in a core's L2 cache, a byte costs several times more.
"""

from __future__ import annotations

import argparse
import collections
import sys
import time
from pathlib import Path
from typing import Sequence

import torch
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils._pytree import tree_leaves

if __package__ in (None, ""):  # run as a script: make `benchmarks` importable
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.common import format_table, set_threads  # noqa: E402
from benchmarks.env_throughput import samarl_stepper  # noqa: E402

_INDEXING = {"index_select", "gather", "index", "take"}
_HELPERS = ("tensorops.py",)


def _bytes(t: torch.Tensor) -> int:
    """The memory a tensor operand spans: its own size, or its storage's if that is smaller (an
    expanded view reads each element of its storage once)."""
    own = t.numel() * t.element_size()
    return min(own, t.untyped_storage().nbytes()) if t.device.type != "meta" else own


def _stage(lines: bool) -> str:
    """The innermost samarl function on the caller's stack, as `package/module:function`, or
    with `lines` its line, as `package/module.py:line function`."""
    frame = sys._getframe(2)
    while frame is not None:
        path = Path(frame.f_code.co_filename)
        if "samarl" in path.parts and path.name not in _HELPERS:
            parts = path.parts
            module = "/".join(parts[len(parts) - 1 - parts[::-1].index("samarl") + 1 :])
            if lines:
                return f"{module}:{frame.f_lineno} {frame.f_code.co_name}"
            return module.removesuffix(".py") + ":" + frame.f_code.co_name
        frame = frame.f_back
    return "(outside samarl)"


class TrafficCounter(TorchDispatchMode):
    """Counts operators and their bytes per stage while active."""

    def __init__(self, lines: bool = False) -> None:
        super().__init__()
        self.lines = lines
        self.ops: collections.Counter[str] = collections.Counter()
        self.bytes: collections.Counter[str] = collections.Counter()

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        out = func(*args, **(kwargs or {}))
        inputs = [t for t in tree_leaves((args, kwargs)) if isinstance(t, torch.Tensor)]
        outputs = [t for t in tree_leaves(out) if isinstance(t, torch.Tensor)]
        storages = {t.untyped_storage().data_ptr() for t in inputs}
        if not func._schema.is_mutable and outputs and all(t.untyped_storage().data_ptr() in storages for t in outputs):
            return out  # a view: nothing moves
        moved = sum(_bytes(t) for t in outputs)
        if func.overloadpacket.__name__ in _INDEXING and inputs:
            picked = sum(t.numel() for t in outputs) * inputs[0].element_size()
            moved += min(picked, _bytes(inputs[0])) + sum(_bytes(t) for t in inputs[1:])
        else:
            moved += sum(_bytes(t) for t in inputs)
        stage = _stage(self.lines)
        self.ops[stage] += 1
        self.bytes[stage] += moved
        return out


def measure(
    preset: str, num_envs: int, network: str | None, start: int, steps: int, seed: int = 0, lines: bool = False
) -> TrafficCounter:
    """Step samarl's environment `start` times, then count `steps` steps (by line with `lines`)."""
    stepper, _ = samarl_stepper(preset, num_envs, seed, network)
    for _ in range(start):
        stepper.step()
    counter = TrafficCounter(lines)
    with counter:
        for _ in range(steps):
            stepper.step()
    return counter


def table(counter: TrafficCounter, steps: int, top: int, markdown: bool = False) -> str:
    total_ops, total_bytes = sum(counter.ops.values()), sum(counter.bytes.values())
    rows = [["whole step", f"{total_ops / steps:.0f}", f"{total_bytes / steps / 1e6:.1f}", "100.0"]]
    for stage, moved in counter.bytes.most_common(top):
        rows.append(
            [
                stage,
                f"{counter.ops[stage] / steps:.0f}",
                f"{moved / steps / 1e6:.1f}",
                f"{100 * moved / total_bytes:.1f}",
            ]
        )
    return format_table(["stage (samarl function or line)", "operators/step", "MB/step", "% of bytes"], rows, markdown)


BANDWIDTH_SIZES = (12_288, 49_152, 147_456, 442_368, 1_769_472, 7_077_888)


def bandwidth(sizes: Sequence[int] = BANDWIDTH_SIZES, calls: int = 100) -> list[tuple[int, float, float, float, float]]:
    """Per size: (floats per operand, µs and GB/s of `a * b`, µs and GB/s of `mul(..., out=)`); the
    bytes of one call are 3 x 4 x floats (two operands read, one result written)."""
    rows = []
    for n in sizes:
        a, b, out = torch.rand(n), torch.rand(n), torch.empty(n)
        row = [n]
        for call in (lambda: a * b, lambda: torch.mul(a, b, out=out)):  # noqa: B023
            for _ in range(5):
                call()
            start = time.perf_counter()
            for _ in range(calls):
                call()
            us = (time.perf_counter() - start) / calls * 1e6
            row += [us, 12 * n / us / 1e3]
        rows.append(tuple(row))
    return rows


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--preset", default="12v4-calm", help="samarl preset (default 12v4-calm)")
    p.add_argument("--num-envs", type=int, default=1024, help="batch size B (default 1024)")
    p.add_argument(
        "--network",
        choices=("acoustic", "ideal"),
        default="acoustic",
        help="the network the step runs over (default acoustic, the presets' own)",
    )
    p.add_argument("--from", dest="start", type=int, default=3, help="steps taken before counting (default 3)")
    p.add_argument("--steps", type=int, default=20, help="steps counted (default 20: one task-allocation period)")
    p.add_argument("--top", type=int, default=20, help="stages listed, by bytes (default 20)")
    p.add_argument("--lines", action="store_true", help="by source line instead of by function")
    p.add_argument("--markdown", action="store_true", help="print the table as markdown")
    p.add_argument(
        "--bandwidth",
        action="store_true",
        help="instead, time an elementwise product at operand sizes from 12,288 to 7,077,888 floats",
    )
    args = p.parse_args(argv)
    for name in ("num_envs", "steps", "top"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be at least 1, got {getattr(args, name)}")
    if args.start < 0:
        p.error(f"--from must be at least 0, got {args.start}")
    return args


def main(argv: Sequence[str] | None = None) -> None:
    args = parse_args(argv)
    set_threads(1)
    if args.bandwidth:
        headers = ["floats per operand", "a * b µs", "GB/s", "mul(out=) µs", "GB/s"]
        rows = [
            [f"{n:,}", f"{us:.1f}", f"{gbs:.1f}", f"{us_out:.1f}", f"{gbs_out:.1f}"]
            for n, us, gbs, us_out, gbs_out in bandwidth()
        ]
        print(format_table(headers, rows, args.markdown))
        return
    counter = measure(
        args.preset,
        args.num_envs,
        None if args.network == "acoustic" else args.network,
        args.start,
        args.steps,
        lines=args.lines,
    )
    print(
        f"samarl `{args.preset}` over the {args.network} network, B = {args.num_envs}, "
        f"{args.steps} steps from step {args.start}: per step\n"
    )
    print(table(counter, args.steps, args.top, args.markdown))


if __name__ == "__main__":
    main()
