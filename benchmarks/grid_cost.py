"""What a sweep grid costs: each algorithm's training rate at the grid's own settings, measured,
and the grid's wall time on W cores worked out from it.

    python benchmarks/grid_cost.py --grid configs/grids/learning.toml --presets 4v2-calm 12v4-calm \\
        --json out/grid_cost.json

For every algorithm of the grid and each named preset, one short `samarl.experiments.train.train`
run with exactly the settings the sweep would give it (`plan_runs`: worlds, hyperparameters,
trainer settings), in a temporary folder, for `--measure` environment steps after its warm-up
(off-policy: the random warm-up is run and timed first, then the run is resumed for the measured
steps, so the rate is that of learning). In-training evaluations are turned off while measuring;
the closing evaluation (with its checkpoint) is timed and added once per evaluation interval of
the grid. Reported per run: environment steps per second, the
minutes one run of the grid's budget takes on one core, the grid's core-hours (every cell at its
seed count) and its wall time on `--cores` cores. MA-A3C's workers take `cpus` cores each run,
and its rate is that of all of them together.

Presets not measured (6v3) are interpolated from the measured ones by agent count (a run's time
per step grows about linearly with the agents of a world), and the table says so.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository root, for `benchmarks`

from benchmarks.common import machine_info  # noqa: E402
from samarl.env.factory import resolve_config  # noqa: E402
from samarl.experiments.runs import write_json_atomic  # noqa: E402
from samarl.experiments.sweep import load_grid, plan_runs  # noqa: E402


def _train(spec, run_dir: Path, total: int, resume: bool) -> tuple[float, float]:
    """(seconds of the training loop, seconds of the rest: the closing evaluation and checkpoint)."""
    from samarl.experiments.train import train

    trainer = {**spec.trainer_set, "eval_interval": 0, "checkpoint_interval": 0, "torch_threads": 1}
    start = time.perf_counter()
    summary = train(
        spec.algo,
        spec.preset,
        seed=spec.seed,
        run_dir=run_dir,
        total_env_steps=total,
        num_envs=spec.num_envs,
        eval_episodes=spec.eval_episodes,
        scenario_overrides=spec.scenario_set,
        algo_overrides=spec.algo_set,
        trainer_overrides=trainer,
        resume=resume,
        progress=False,
    )
    whole = time.perf_counter() - start
    return float(summary["seconds"]), whole - float(summary["seconds"])


def measure(spec, steps: int) -> dict[str, Any]:
    """Env steps per second of `spec` after its warm-up, for `steps` steps (whole batched steps),
    and the seconds of one evaluation with its checkpoint."""
    warmup = int(spec.trainer_set.get("warmup_steps", 0))
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp) / "run"
        warm_s = _train(spec, run_dir, warmup, resume=False)[0] if warmup else 0.0
        learn_s, eval_s = _train(spec, run_dir, warmup + steps, resume=bool(warmup))
    return {
        "warmup_steps": warmup,
        "warmup_s": warm_s,
        "steps": steps,
        "seconds": learn_s,
        "sps": steps / learn_s,
        "eval_s": eval_s,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grid", default="configs/grids/learning.toml")
    ap.add_argument("--presets", nargs="+", default=["4v2-calm", "12v4-calm"], help="presets to measure")
    ap.add_argument("--algos", nargs="+", help="only these algorithms of the grid")
    ap.add_argument("--measure", type=int, default=65_536, help="env steps measured after warm-up (default 65,536)")
    ap.add_argument("--cores", type=int, default=2, help="cores the grid's wall time is worked out for")
    ap.add_argument("--headline-seeds", type=int, default=5, help="seeds of the headline cells")
    ap.add_argument("--json", help="write the measurements and the estimate here")
    args = ap.parse_args(argv)

    grid = load_grid(args.grid)
    specs = {
        (s.algo, s.preset): s
        for s in plan_runs(grid, tempfile.gettempdir())
        if s.seed == grid.seeds[0] and s.preset in args.presets and (not args.algos or s.algo in args.algos)
    }
    rates: dict[str, dict[str, Any]] = {}
    for (algo, preset), spec in specs.items():
        m = measure(spec, args.measure)
        m["cpus"] = spec.cpus
        rates.setdefault(algo, {})[preset] = m
        print(
            f"{algo:8s} {preset:16s} {m['sps']:8.0f} env steps/s ({m['steps']:,} steps in {m['seconds']:.0f} s)",
            flush=True,
        )

    # the grid's cost: every (algo, preset) cell at its seed count, at the grid's budget
    spec_eval = {a: s.trainer_set.get("eval_interval", 0) for (a, _), s in specs.items()}
    agents = {p: resolve_config(p).episode.n_auvs for p in grid.presets}
    headline = {"4v2-calm", "12v4-calm", "12v4-interfered"}
    rows, core_hours = [], 0.0
    for algo, by_preset in rates.items():
        measured = {resolve_config(p).episode.n_auvs: m for p, m in by_preset.items()}
        for preset in grid.presets:
            m = by_preset.get(preset)
            if m is None:  # the same scale measured in the other condition, else interpolated by agents
                same = [q for q in by_preset if q.partition("-")[0] == preset.partition("-")[0]]
                if same:
                    sec_per_step, how = 1 / by_preset[same[0]]["sps"], f"as {same[0]}"
                else:
                    (n0, m0), (n1, m1) = sorted(measured.items())[:1][0], sorted(measured.items())[-1]
                    t0, t1 = 1 / m0["sps"], 1 / m1["sps"]
                    n = agents[preset]
                    sec_per_step, how = t0 + (t1 - t0) * (n - n0) / max(n1 - n0, 1), "interpolated"
            else:
                sec_per_step, how = 1 / m["sps"], "measured"
            cpus = next(iter(by_preset.values()))["cpus"]
            seeds = args.headline_seeds if preset in headline else len(grid.seeds)
            evals = grid.steps // max(int(spec_eval.get(algo, 0)), 1) if spec_eval.get(algo) else 1
            eval_s = next(iter(by_preset.values()))["eval_s"] if m is None else m["eval_s"]
            run_min = (grid.steps * sec_per_step + evals * eval_s) / 60
            cell_core_h = seeds * run_min * cpus / 60
            core_hours += cell_core_h
            rows.append(
                {
                    "algo": algo,
                    "preset": preset,
                    "sps": 1 / sec_per_step,
                    "how": how,
                    "run_minutes": run_min,
                    "seeds": seeds,
                    "core_hours": cell_core_h,
                }
            )
    print()
    print(f"| algorithm | scenario | env steps/s | | one run of {grid.steps:,} steps | seeds | core-hours |")
    print("|---|---|---:|---|---:|---:|---:|")
    for r in rows:
        print(
            f"| {r['algo']} | {r['preset']} | {r['sps']:,.0f} | {r['how']} | {r['run_minutes']:.0f} min | "
            f"{r['seeds']} | {r['core_hours']:.1f} |"
        )
    wall = core_hours / args.cores
    print(f"\nthe grid: {core_hours:,.0f} core-hours, {wall:,.0f} h on {args.cores} cores")
    if args.json:
        write_json_atomic(
            args.json,
            {
                "grid": args.grid,
                "budget": grid.steps,
                "measured": rates,
                "cells": rows,
                "core_hours": core_hours,
                "cores": args.cores,
                "wall_hours": wall,
                "machine": machine_info(),
            },
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
