"""The main job, `samarl demo`: train SA-MARL for a few minutes, compare it, draw it.

1. train SA-MARL from scratch on the preset (default `4v2-calm`, 256 worlds per seed) with two
   seeds side by side, one per core, through the local sweep backend, printing each run's steps,
   latest evaluation accuracy and time left: the demo directory *is* a sweep directory,
   OUT/samarl/PRESET/seedS/, so every later command (`samarl eval`, `view`, `report`) reads it;
2. the final evaluation of each seed (deterministic policy, `episodes` worlds from seeds disjoint
   from training) and the same for the scripted controller, a uniform random policy and, on
   4v2-calm, the SA-MARL policy shipped in the package (trained longer by the same command, see
   `shipped_policy`), on the worlds of seed 0, written to OUT/_reference/POLICY/PRESET/;
3. the report of the directory (figures and results.md, samarl.experiments.report), a
   convergence figure of the one preset, and two interactive 3-D replays: SA-MARL's first
   evaluation episode and the scripted controller's on the same world.

A second `samarl demo` with the same OUT skips what is complete (the sweep's rules), so a
killed demo continues where it stopped.
"""

from __future__ import annotations

import os
import shutil
from importlib import resources
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from samarl.env.config import ScenarioConfig
from samarl.env.factory import resolve_config
from samarl.experiments import report as report_mod
from samarl.experiments.defaults import DEMO_ALGO, DEMO_NUM_ENVS, DEMO_SEEDS, DEMO_STEPS
from samarl.experiments.final_eval import (
    evaluate_baseline,
    evaluate_run,
    final_eval_seed,
    metric_arrays,
    write_episode_replay,
)
from samarl.experiments.runs import EVAL_FINAL, read_json, read_scenario
from samarl.experiments.stats import mean_ci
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


def _pooled(records: list[dict[str, Any]], key: str) -> np.ndarray:
    return np.concatenate([metric_arrays(r).get(key, np.array([np.nan])) for r in records])


def comparison_table(learned: list[dict[str, Any]], references: Mapping[str, dict[str, Any]]) -> str:
    """Markdown: each metric's mean and 95 % interval over evaluation episodes (SA-MARL's episodes of
    every seed pooled)."""
    columns = {
        "SA-MARL": learned,
        **{("SA-MARL shipped" if name == SHIPPED else name): [rec] for name, rec in references.items()},
    }
    header = "| metric | " + " | ".join(columns) + " |"
    lines = [header, "|---|" + "---|" * len(columns)]
    for key, title, decimals in SHOWN:
        cells = []
        for records in columns.values():
            s = mean_ci(_pooled(records, key))
            cells.append(f"{s.mean:.{decimals}f} [{s.low:.{decimals}f}, {s.high:.{decimals}f}]" if s.n else "—")
        lines.append(f"| {title} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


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

    references = {}
    shipped = shipped_policy(cfg)
    if shipped is not None:
        ref_dir = out / report_mod.REFERENCE_DIR / SHIPPED / cfg.name
        if not (ref_dir / EVAL_FINAL).exists():
            shutil.copytree(shipped, ref_dir, dirs_exist_ok=True)
            log(
                f"evaluating the shipped SA-MARL policy ({read_json(ref_dir / 'run.json')['exported_from']['env_steps']:,} "
                f"env steps of training) on the same worlds"
            )
            evaluate_run(ref_dir, episodes=episodes, seed=final_eval_seed(seeds[0]), progress=progress)
        references[SHIPPED] = read_json(ref_dir / EVAL_FINAL)
    for policy in ("scripted", "random"):
        ref_dir = out / report_mod.REFERENCE_DIR / policy / cfg.name
        if (ref_dir / EVAL_FINAL).exists():
            references[policy] = read_json(ref_dir / EVAL_FINAL)
        else:
            references[policy] = evaluate_baseline(
                policy, ref_dir, cfg, episodes=episodes, seed=final_eval_seed(seeds[0]), progress=progress
            )
    run_dirs = [out / DEMO_ALGO / cfg.name / f"seed{s}" for s in seeds]
    learned = [read_json(d / EVAL_FINAL) for d in run_dirs]
    table = comparison_table(learned, references)

    written = report_mod.write_report(out, out / "report")
    sweep_data = report_mod.load_sweep(out, skip=out / "report")
    written["convergence_demo"] = figures.plot_convergence(
        report_mod.convergence_panels(sweep_data, [[cfg.name]]), out / "convergence", report_mod.CONVERGENCE_CAPTION
    )
    written["replay"] = [write_episode_replay(run_dirs[0], 0, out / "replay.html", progress=progress)]
    written["replay_scripted"] = [
        write_episode_replay(
            out / report_mod.REFERENCE_DIR / "scripted" / cfg.name, 0, out / "replay_scripted.html", progress=progress
        )
    ]
    return {"table": table, "written": written, "runs": [str(d) for d in run_dirs]}


__all__ = ["run_demo", "comparison_table", "DEMO_STEPS", "DEMO_NUM_ENVS", "DEMO_SEEDS", "DEMO_ALGO"]
