"""The main job, `samarl demo`: train SA-MARL for a few minutes, compare it, draw it.

1. train SA-MARL from scratch on the preset (default `4v2-calm`, 256 worlds per seed) with two
   seeds side by side, one per core, through the local sweep backend, printing each run's steps,
   latest evaluation accuracy and time left: the demo directory *is* a sweep directory,
   OUT/samarl/PRESET/seedS/, so every later command (`samarl eval`, `view`, `report`) reads it;
2. the final evaluation of each seed (deterministic policy, `episodes` worlds from seeds disjoint
   from training) and the same for the scripted controller, a uniform random policy and, on
   4v2-calm, the SA-MARL policy shipped in the package (trained longer by the same command, see
   `shipped_policy`), each on the final-evaluation worlds of every training seed, written to
   OUT/_reference/POLICY/PRESET/seedS/, so that every column of the comparison is a mean over
   seeds with the same interval as the report's;
3. the report of the directory (figures and results.md, samarl.experiments.report), a
   convergence figure of the one preset, and two interactive 3-D replays: SA-MARL's first
   evaluation episode and the scripted controller's on the same world.

A second `samarl demo` with the same OUT skips what is complete (the sweep's rules), so a
killed demo continues where it stopped.
"""

from __future__ import annotations

import math
import os
import shutil
from importlib import resources
from pathlib import Path
from typing import Any, Callable, Mapping


from samarl.env.config import ScenarioConfig
from samarl.env.factory import resolve_config
from samarl.experiments import report as report_mod
from samarl.experiments.defaults import DEMO_ALGO, DEMO_NUM_ENVS, DEMO_SEEDS, DEMO_STEPS
from samarl.experiments.final_eval import evaluate_baseline, evaluate_run, final_eval_seed, write_episode_replay
from samarl.experiments.report_cells import algorithm_cell, reference_cell
from samarl.experiments.runs import EVAL_FINAL, read_json, read_scenario
from samarl.experiments.sweep_reader import REFERENCE_DIR, Sweep, load_sweep
from samarl.experiments.sweep import load_grid, sweep
from samarl.viz import figures

SHOWN = tuple(m for m in report_mod.METRICS if m[0] in ("accuracy", "coverage", "distance_error_m", "collisions")) + (
    ("return", "return", 1),
)
"""(metric, title, decimals) of the demo's comparison: the report's columns that say how well it tracks."""


SHIPPED = "samarl-shipped"
"""The reference name of the SA-MARL policy shipped in the package (samarl/pretrained/)."""


def shipped_policy(cfg: ScenarioConfig) -> Path | None:
    """The SA-MARL policy shipped for this scenario (a policy-only run directory), or None: one is
    shipped for 4v2-calm, trained by `samarl train --algo samarl --preset 4v2-calm --steps 5242880
    --algo-set anneal_lr=true` and exported with `samarl export` (README, "The shipped
    policy"); it serves only the scenario it was trained on."""
    path = Path(str(resources.files("samarl") / "pretrained" / f"samarl-{cfg.name}"))
    if not (path / "checkpoint.pt").exists():
        return None
    # Compared as validated configurations: a field added since it was shipped takes its default.
    if read_scenario(path).model_dump(mode="json") != cfg.model_dump(mode="json"):
        return None
    return path


def comparison_table(sweep: Sweep, preset: str, references: list[str]) -> str:
    """Markdown: each metric's mean and 95 % interval over seeds (stats.interval), the same cells
    as the report's results.md: SA-MARL's value of a seed is the mean over its final-evaluation
    episodes, each reference's the mean over the same worlds."""
    cells = {"SA-MARL": lambda m: algorithm_cell(sweep, DEMO_ALGO, preset, m)}
    for name in references:
        cells["SA-MARL shipped" if name == SHIPPED else name] = lambda m, name=name: reference_cell(
            sweep, name, preset, m
        )
    header = "| metric | " + " | ".join(cells) + " |"
    lines = [header, "|---|" + "---|" * len(cells)]
    for key, title, decimals in SHOWN:
        row = []
        for cell_of in cells.values():
            cell = cell_of(key)
            s = cell.summary if cell is not None else None
            if s is None or not s.n:
                row.append("—")
            elif math.isfinite(s.low) and math.isfinite(s.high):
                row.append(f"{s.mean:.{decimals}f} [{s.low:.{decimals}f}, {s.high:.{decimals}f}]")
            else:
                row.append(f"{s.mean:.{decimals}f}")
        lines.append(f"| {title} | " + " | ".join(row) + " |")
    return "\n".join(lines)


def _evaluate_references(
    out: Path, cfg: ScenarioConfig, seeds: tuple[int, ...], episodes: int, progress: bool, log
) -> list[str]:
    """The references on the final-evaluation worlds of each training seed, in
    OUT/_reference/POLICY/PRESET/seedS/ (one evaluation each; complete ones are kept)."""
    names = []
    shipped = shipped_policy(cfg)
    if shipped is not None:
        names.append(SHIPPED)
        for s in seeds:
            ref_dir = out / REFERENCE_DIR / SHIPPED / cfg.name / f"seed{s}"
            if not (ref_dir / EVAL_FINAL).exists():
                shutil.copytree(shipped, ref_dir, dirs_exist_ok=True)
                steps = read_json(ref_dir / "run.json")["exported_from"]["env_steps"]
                log(f"evaluating the shipped SA-MARL policy ({steps:,} env steps of training) on seed {s}'s worlds")
                evaluate_run(ref_dir, episodes=episodes, seed=final_eval_seed(s), progress=progress)
    for policy in ("scripted", "random"):
        names.append(policy)
        for s in seeds:
            ref_dir = out / REFERENCE_DIR / policy / cfg.name / f"seed{s}"
            if not (ref_dir / EVAL_FINAL).exists():
                evaluate_baseline(policy, ref_dir, cfg, episodes=episodes, seed=final_eval_seed(s), progress=progress)
    return names


def run_demo(
    out: str | os.PathLike = "out/demo",
    *,
    preset: str = "4v2-calm",
    steps: int = DEMO_STEPS,
    seeds: tuple[int, ...] = DEMO_SEEDS,
    num_envs: int = DEMO_NUM_ENVS,
    episodes: int = 20,
    scenario_overrides: Mapping[str, Any] | None = None,
    workers: int | None = None,
    progress: bool = True,
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Run the demo into `out`; returns the paths written and the comparison table."""
    out = Path(out)
    overrides = dict(scenario_overrides or {})
    cfg = resolve_config(preset, overrides)
    grid = load_grid(
        algos=[DEMO_ALGO],
        presets=[preset],
        seeds=list(seeds),
        steps=steps,
        num_envs=num_envs,
        eval_episodes=episodes,
        scenario_set=overrides,
        trainer_set={"eval_interval": max(steps // 8, num_envs), "checkpoint_interval": max(steps // 4, num_envs)},
    )
    log(f"training SA-MARL on {cfg.name}: {len(seeds)} seeds x {steps} env steps ({num_envs} worlds each)")
    result = sweep(grid, out, workers=workers if workers is not None else len(seeds), progress=progress, log=log)
    if result.failed:
        raise RuntimeError("the demo's training failed:\n" + "\n".join(o.error or o.run for o in result.failed))

    references = _evaluate_references(out, cfg, seeds, episodes, progress, log)
    run_dirs = [out / DEMO_ALGO / cfg.name / f"seed{s}" for s in seeds]

    written = report_mod.write_report(out, out / "report")
    sweep_data = load_sweep(out, skip=out / "report")
    table = comparison_table(sweep_data, cfg.name, references)
    written["convergence_demo"] = figures.plot_convergence(
        report_mod.convergence_panels(sweep_data, [[cfg.name]]), out / "convergence", report_mod.CONVERGENCE_CAPTION
    )
    written["replay"] = [write_episode_replay(run_dirs[0], 0, out / "replay.html", progress=progress)]
    written["replay_scripted"] = [
        write_episode_replay(
            out / REFERENCE_DIR / "scripted" / cfg.name / f"seed{seeds[0]}",
            0,
            out / "replay_scripted.html",
            progress=progress,
        )
    ]
    return {"table": table, "written": written, "runs": [str(d) for d in run_dirs]}


__all__ = ["run_demo", "comparison_table", "DEMO_STEPS", "DEMO_NUM_ENVS", "DEMO_SEEDS", "DEMO_ALGO"]
