"""`samarl report DIR`: the figures and results tables of a sweep directory (docs/environment.md: Metrics).

The files it reads and how they are checked: samarl.experiments.sweep_reader.

Written to the output folder (default DIR/report): convergence, accuracy_polar,
accuracy_collisions, communication, performance_profile and one snapshot_SCALE figure per scale,
each as PNG and PDF, `results.md` and `results.json`.
How curves are binned and intervals computed: docs/pipeline-report.md.
"""

from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from samarl.experiments import aggregate
from samarl.experiments.sweep_reader import (
    CONDITIONS,
    PAPER_SCALES,
    ReportError,
    Run,
    Sweep,
    load_sweep,
    preset_order,
)
from samarl.experiments.report_cells import (
    METRICS,
    SMOOTH_BINS,
    bin_width,
    binned,
    convergence_curve,
    seed_goal,
    smoothed,
    table_rows,
)
from samarl.experiments.report_markdown import CONVERGENCE_CAPTION, results_markdown
from samarl.viz import figures
from samarl.viz.figures import Bar, Panel


def _scale_title(preset: str) -> str:
    scale, _, condition = preset.partition("-")
    m = re.fullmatch(r"(\d+)v(\d+)", scale)
    title = f"{m[1]} AUVs tracking {m[2]} targets" if m else scale
    return title + (f" ({condition})" if condition and condition != "calm" else "")


def convergence_panels(sweep: Sweep, presets: list[list[str]]) -> list[list[Panel]]:
    panels = []
    for row in presets:
        out = []
        for preset in row:
            runs = [r for r in sweep.runs if r.preset == preset]
            if not runs:
                out.append(Panel(_scale_title(preset), {}, f"{preset}: no runs in this sweep"))
                continue
            width = bin_width(max(len(r.returns) for r in runs))
            curves = {}
            for algo in sweep.algorithms():
                curve = convergence_curve([r.returns for r in sweep.cell(algo, preset)], width)
                if curve is not None:
                    curves[algo] = curve
            note = f"bins of {width} episode{'s' if width > 1 else ''}, smoothed over {SMOOTH_BINS} bins"
            if not curves:
                note = f"{preset}: no finished training episode yet"
            out.append(Panel(_scale_title(preset), curves, note))
        panels.append(out)
    return panels


# ------------------------------------------------------------------------------ formatting


def _json_number(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


# ------------------------------------------------------------------------------ snapshots


def snapshot_run(sweep: Sweep, scale: str) -> Run | None:
    """SA-MARL seed 0 where it recorded trajectories, else the first algorithm (calm first)."""
    order = {a: k for k, a in enumerate(sweep.algorithms())}
    candidates = [
        r for r in sweep.runs if r.preset.partition("-")[0] == scale and (r.path / "trajectories.npz").exists()
    ]
    if not candidates:
        return None
    return min(
        candidates,
        key=lambda r: (order[r.algorithm], r.seed != 0, r.seed, r.preset.partition("-")[2] != "calm", r.preset),
    )


def snapshot_scene(run: Run):
    """The first recorded evaluation world of `run` as a `SceneData`. The trajectories hold the
    moving parts; terrain and obstacles are regenerated from scenario.json and the evaluation seed
    (the npz's `seed` entry, else eval_final.json's), and the regenerated launch positions must
    equal the recorded first frame, or the snapshot is refused."""
    from samarl.env.config import ConfigError, load_config
    from samarl.env.tracking_env import TrackingEnv
    from samarl.viz.scene import scene_from_episode

    from samarl.experiments.files import RunError, read_npz

    path = run.path / "trajectories.npz"
    try:
        traj = read_npz(path, required=("auv_pos", "target_pos", "assignment", "alive", "ring_points", "topology"))
    except RunError as exc:
        raise ReportError(str(exc)) from None
    if "seed" in traj:
        seed = int(traj.pop("seed"))
    elif run.final is not None and isinstance(run.final.get("seed"), int):
        seed = run.final["seed"]
    else:
        raise ReportError(f"{path}: no evaluation seed (neither a 'seed' entry nor eval_final.json's 'seed')")
    try:
        cfg = load_config(run.scenario)
    except ConfigError as exc:
        raise ReportError(f"{run.path / 'scenario.json'}: {exc}") from None
    worlds = traj["auv_pos"].shape[1]
    env = TrackingEnv(cfg, num_envs=worlds, seed=seed)
    env.reset(seed=seed)
    if not np.allclose(env.worlds.auv.pos.cpu().numpy(), traj["auv_pos"][0], atol=1e-3):
        raise ReportError(
            f"{path}: the worlds regenerated from scenario.json with seed {seed} do not start where "
            "the recording starts, so terrain and obstacles cannot be drawn"
        )
    title = f"{figures.label(run.algorithm)}, {run.preset}, seed {run.seed}: evaluation episode 0"
    return scene_from_episode(env, traj, 0, title=title)


def write_snapshot(scene, stem: Path) -> list[Path]:
    from samarl.viz.snapshot import plot_phases

    paths = []
    for ext in ("png", "pdf"):
        path = stem.with_name(f"{stem.name}.{ext}")
        tmp = stem.with_name(f".{stem.name}.tmp.{ext}")
        plot_phases(scene, str(tmp))
        os.replace(tmp, path)
        paths.append(path)
    return paths


# ------------------------------------------------------------------------------ the report


def _panel_grid(presets: list[str]) -> list[list[str]]:
    """Rows of conditions × columns of scales, only those with a preset in `presets` (a cell
    inside the grid without runs still gets its panel, saying so)."""
    split = [p.partition("-") for p in presets]
    scales = list(dict.fromkeys(s for s, _, _ in split))
    conditions = [c for c in CONDITIONS if any(k == c for _, _, k in split)]
    conditions += sorted({k for _, _, k in split} - set(conditions))
    return [[f"{s}-{c}" for s in scales] for c in conditions]


def _interval_note(references: str) -> str:
    """The whiskers' caption of the report's figures; `references` says how they are drawn."""
    return (
        "Whiskers: 95 % bootstrap interval over seeds, inside the quantity's range; a seed's value is the "
        f"mean over its final-evaluation episodes. References ({references}): over the worlds of each "
        "training seed, or over the episodes of a single evaluation."
    )


def write_report(root: str | os.PathLike, out: str | os.PathLike | None = None) -> dict[str, list[Path]]:
    """Read the sweep under `root`, write figures, results.md and results.json to `out`
    (default root/report). Returns {item: [paths written]}."""
    root = Path(root)
    out = Path(out) if out is not None else root / "report"
    sweep = load_sweep(root, skip=out)
    out.mkdir(parents=True, exist_ok=True)
    written: dict[str, list[Path]] = {}
    notes: list[str] = []

    # (a) convergence: the paper's scenarios (calm row, interfered row) that the sweep ran, then
    # the presets beyond them in a second figure; a scale or condition without runs gets no panel
    ran = {r.preset for r in sweep.runs}
    paper = [f"{s}-{c}" for c in CONDITIONS for s in PAPER_SCALES]
    for key, names in (
        ("convergence", paper),
        ("convergence_beyond", [p for p in preset_order(ran) if p not in paper]),
    ):
        rows = _panel_grid([p for p in names if p in ran])
        if rows:
            written[key] = figures.plot_convergence(convergence_panels(sweep, rows), out / key, CONVERGENCE_CAPTION)

    # (b) tracking accuracy as a circular bar chart; (c) communication
    def by_scenario(metric: str) -> dict[str, dict[str, Bar]]:
        values: dict[str, dict[str, Bar]] = {}
        for preset, name, cell in table_rows(sweep, metric):
            values.setdefault(preset, {})[name] = cell.bar
        return values

    accuracy = by_scenario("accuracy")
    if accuracy:
        written["accuracy_polar"] = figures.plot_polar_bars(
            accuracy, out / "accuracy_polar", "Tracking accuracy", _interval_note("hatched")
        )
        written["accuracy_collisions"] = figures.plot_tradeoff(
            accuracy,
            by_scenario("collisions"),
            out / "accuracy_collisions",
            _interval_note("squares") + " Random actions are left out (accuracy near 0, collisions far off the scale).",
            leave_out=("random",),
        )
    else:
        notes.append("No run has eval_final.json yet: the accuracy and communication figures are not drawn.")
    comm = [
        ("beacon delivery ratio", by_scenario("delivery_ratio")),
        ("bits per AUV per second", by_scenario("bits_per_auv_s")),
    ]
    comm = [(name, v) for name, v in comm if v]
    if comm:
        written["communication"] = figures.plot_grouped_bars(comm, out / "communication", _interval_note("hatched"))
    agg = aggregate.across_scenarios(sweep)
    if agg is not None:
        written["performance_profile"] = figures.plot_performance_profiles(
            aggregate.PROFILE_THRESHOLDS,
            agg.profiles,
            out / "performance_profile",
            f"Over {', '.join(agg.scenarios)}; band: 95 % stratified-bootstrap interval.",
        )

    # (d) 3-D snapshots, one per scale
    scales = list(dict.fromkeys(p.partition("-")[0] for p in preset_order({r.preset for r in sweep.runs})))
    snapshot_lines = []
    for scale in scales:
        run = snapshot_run(sweep, scale)
        if run is None:
            snapshot_lines.append(f"- {scale}: skipped, no run of this scale has trajectories.npz.")
            continue
        try:
            paths = write_snapshot(snapshot_scene(run), out / f"snapshot_{scale}")
        except ReportError as exc:
            snapshot_lines.append(f"- {scale}: skipped, {exc}")
            continue
        written[f"snapshot_{scale}"] = paths
        rel = run.path.relative_to(root).as_posix()
        snapshot_lines.append(
            f"- {scale}: [{paths[0].name}]({paths[0].name}) ([PDF]({paths[1].name})), "
            f"from `{rel}/trajectories.npz`: initial, middle and final phase of evaluation episode 0."
        )

    # (e) results.md and results.json
    from samarl.experiments.runs import write_text_atomic

    md = results_markdown(sweep, written, notes, snapshot_lines, agg)
    written["results.md"] = [write_text_atomic(out / "results.md", md)]
    written["results.json"] = [write_text_atomic(out / "results.json", json.dumps(_results_json(sweep, agg), indent=1))]
    return written


def _results_json(sweep: Sweep, agg: aggregate.Aggregate | None = None) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for metric in [m for m, _, _ in METRICS] + ["return"]:
        for preset, name, cell in table_rows(sweep, metric):
            s = cell.summary
            out.setdefault(preset, {}).setdefault(name, {})[metric] = {
                "mean": _json_number(s.mean),
                "low": _json_number(s.low),
                "high": _json_number(s.high),
                "n": s.n,
                "over": cell.over,
                "seeds": s.n if cell.over == "seeds" else None,
                "seed_goal": seed_goal(preset) if cell.over == "seeds" else None,
                "values": [_json_number(v) for v in cell.values],
            }
    result: dict[str, Any] = {"scenarios": out}
    if agg is not None:
        result["across_scenarios"] = {
            **_aggregate_json(agg),
            "partial": {a: _aggregate_json(pair) for a, pair in agg.partial.items()},
        }
    return result


def _aggregate_json(agg: aggregate.Aggregate) -> dict[str, Any]:
    """An aggregate's scenarios and, per algorithm, its seeds, IQM, mean and P(SA-MARL > it)."""
    return {
        "metric": agg.metric,
        "scenarios": agg.scenarios,
        "algorithms": {
            a: {
                "seeds": agg.seeds[a],
                "iqm": [_json_number(v) for v in agg.iqm[a]],
                "mean": [_json_number(v) for v in agg.mean[a]],
                "p_samarl_better": [_json_number(v) for v in agg.improvement[a]] if a in agg.improvement else None,
            }
            for a in agg.iqm
        },
    }


__all__ = ["ReportError", "load_sweep", "write_report", "convergence_curve", "binned", "smoothed", "bin_width"]
