"""The small tuning sweep behind each algorithm's configuration file (issue 4, docs/tuning.md).

    python -m samarl.diagnostics.tuning --out runs/tuning                 # all eight
    python -m samarl.diagnostics.tuning --algos maddpg matd3 --out runs/tuning

Every algorithm gets the same care: its learning rate at three values (the configuration's and a
factor of about three either side), two tuning seeds, on MPE2 `simple_spread_v3` at the budget of
its validation protocol (docs/validation.md). The tuning seeds (10, 11) are not the validation
seeds (0, 1, 2), so the numbers reported there are not the ones the choice was made on.

Each (algorithm, value, seed) is one `mpe_check.run_seed` run; its result is written atomically to
`<out>/<algorithm>/<value>/seed<S>.json` and a finished cell is skipped when the sweep is run
again, so an interrupted sweep resumes where it stopped; sweeps of different algorithms can run
side by side on one `<out>`. `<out>/<algorithm>/summary.json` and the markdown table printed at
the end hold every value's final return per seed and the decision rule's verdict.

Decision rule (fixed before the runs): a value replaces the configuration's only if its mean final
return over the tuning seeds is higher in both seeds and higher on average by more than the
configuration value's own spread between seeds; otherwise the published value stays.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np
import torch

from samarl.algos.registry import algorithm_config
from samarl.experiments.mpe_check import PAPER_SETTINGS, run_seed
from samarl.experiments.runs import read_json, write_json_atomic

TUNING_SEEDS = (10, 11)

# protocol B of docs/validation.md (8 copies, 2 500 warm-up steps, one update per batched step,
# batch 256) for the off-policy learners; protocols C and D at 200 000 steps for the on-policy ones
OFF_POLICY = {
    "env_steps": 30_000,
    "num_envs": 8,
    "warmup": 2_500,
    "updates_per_step": 1.0,
    "eval_interval": 10_000,
    "eval_episodes": 20,
}
MAPPO_PROTOCOL = {
    "env_steps": 200_000,
    "num_envs": 32,
    "warmup": 0,
    "updates_per_step": 1.0,
    "eval_interval": 50_000,
    "eval_episodes": 50,
}
MAA3C_PROTOCOL = {**MAPPO_PROTOCOL, "num_envs": 4}


@dataclasses.dataclass(frozen=True)
class TuningCell:
    """One algorithm's learning-rate axis: the keys set together, the values tried, the fixed rest."""

    algorithm: str
    keys: tuple[str, ...]
    values: tuple[float, ...]
    protocol: dict
    fixed: dict = dataclasses.field(default_factory=dict)


def _off_policy(name: str, fixed: dict | None = None) -> TuningCell:
    return TuningCell(
        name, ("actor_lr", "critic_lr"), (3e-4, 1e-3, 3e-3), OFF_POLICY, {"batch_size": 256, **(fixed or {})}
    )


GRID: dict[str, TuningCell] = {
    "maddpg": _off_policy("maddpg"),
    "matd3": _off_policy("matd3"),
    "masac": _off_policy("masac"),
    "maac": _off_policy("maac"),
    # DSBM's switching windows and shaping horizon scaled to the 30 000-step budget (docs/baselines.md)
    "dsbm": _off_policy("dsbm", {"progress_window": 2_500, "shaping_steps": 10_000}),
    "samarl_offpolicy": _off_policy("samarl_offpolicy"),
    "mappo": TuningCell("mappo", ("actor_lr", "critic_lr"), (2e-4, 7e-4, 2e-3), MAPPO_PROTOCOL),
    "maa3c": TuningCell("maa3c", ("lr",), (1e-4, 3e-4, 1e-3), MAA3C_PROTOCOL),
}


def configured_value(cell: TuningCell) -> float:
    """The value the algorithm's configuration holds for the swept keys on MPE: its configuration
    file, with the MPE settings of `mpe_check.PAPER_SETTINGS` where it has them (MAPPO, whose file
    holds the tracking task's settings)."""
    config = algorithm_config(cell.algorithm, PAPER_SETTINGS.get(cell.algorithm))
    values = {getattr(config, key) for key in cell.keys}
    if len(values) != 1:
        raise ValueError(f"{cell.algorithm}: the swept keys {cell.keys} hold different values {values}")
    return float(values.pop())


def run_cell(cell: TuningCell, value: float, seed: int, out: Path) -> dict:
    """One run, or its stored result when it finished before."""
    path = out / cell.algorithm / f"{value:g}" / f"seed{seed}.json"
    if path.exists():
        return read_json(path)
    overrides = {**cell.fixed, **{key: value for key in cell.keys}}
    result = run_seed(cell.algorithm, seed, **cell.protocol, run_root=path.parent, overrides=overrides)
    write_json_atomic(path, {**result, "overrides": overrides, "protocol": cell.protocol})
    return result


def verdict(cell: TuningCell, finals: dict[float, list[float]]) -> float:
    """The decision rule of the module docstring: the value the configuration should hold."""
    base = configured_value(cell)
    spread = float(np.ptp(finals[base]))
    best = base
    for value, returns in finals.items():
        wins_every_seed = all(r > b for r, b in zip(returns, finals[base]))
        margin = float(np.mean(returns) - np.mean(finals[base]))
        if value != base and wins_every_seed and margin > spread and np.mean(returns) > np.mean(finals[best]):
            best = value
    return best


def sweep(algorithms: list[str], seeds: tuple[int, ...], out: Path) -> dict:
    """Run (or reuse) every cell of these algorithms; their summaries, also written to disk."""
    torch.set_num_threads(1)
    summary: dict = {}
    for name in algorithms:
        cell = GRID[name]
        started = time.time()
        finals = {v: [run_cell(cell, v, s, out)["return_mean"] for s in seeds] for v in cell.values}
        summary[name] = {
            "keys": list(cell.keys),
            "protocol": cell.protocol,
            "fixed": cell.fixed,
            "seeds": list(seeds),
            "configured": configured_value(cell),
            "final_returns": {f"{v:g}": r for v, r in finals.items()},
            "chosen": verdict(cell, finals),
            "seconds_this_invocation": time.time() - started,
        }
        write_json_atomic(out / name / "summary.json", summary[name])
    return summary


def stored_summaries(out: Path) -> dict:
    """Every algorithm's summary under `out`, in the grid's order."""
    return {name: read_json(out / name / "summary.json") for name in GRID if (out / name / "summary.json").exists()}


def markdown(summary: dict) -> str:
    lines = [
        "| algorithm | swept | value: final return per seed (mean) | configured | rule keeps |",
        "|---|---|---|---:|---:|",
    ]
    for name, row in summary.items():
        cells = "; ".join(
            f"{v}: {', '.join(f'{r:.2f}' for r in rs)} ({np.mean(rs):.2f})" for v, rs in row["final_returns"].items()
        )
        lines.append(f"| {name} | {' = '.join(row['keys'])} | {cells} | {row['configured']:g} | {row['chosen']:g} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--algos", nargs="+", default=list(GRID), choices=list(GRID), metavar="ALGO")
    p.add_argument("--seeds", type=int, nargs="+", default=list(TUNING_SEEDS))
    p.add_argument("--out", type=Path, default=Path("runs/tuning"))
    args = p.parse_args(argv)
    sweep(args.algos, tuple(args.seeds), args.out)
    print(markdown(stored_summaries(args.out)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
