"""`samarl report DIR`: the figures and results tables of a sweep directory (docs/environment.md: Metrics).

The files it reads and how they are checked: samarl.experiments.sweep_reader.

Written to the output folder (default DIR/report): convergence, accuracy_polar, communication
and one snapshot_SCALE figure per scale, each as PNG and PDF, `results.md` and `results.json`.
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
from samarl.experiments.stats import INTERVAL_NOTE, Summary, interval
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
    DECIMALS,
    HEADLINE_SCENARIOS,
    HEADLINE_SEEDS,
    LAST_SHARE,
    METRICS,
    MIN_SEEDS,
    SEED_GOAL,
    SMOOTH_BINS,
    CONVERGED_SHARE,
    Cell,
    bin_width,
    convergence_cells,
    interference_cells,
    binned,
    convergence_curve,
    reference_cell,
    reference_order,
    seed_goal,
    seed_shortfalls,
    smoothed,
    table_rows,
)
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


def _num(x: float, decimals: int) -> str:
    return "—" if not math.isfinite(x) else f"{x:.{decimals}f}"


def _interval(s: Summary, decimals: int) -> str:
    if s.n < 2 or not (math.isfinite(s.low) and math.isfinite(s.high)):
        return "—"
    return f"[{s.low:.{decimals}f}, {s.high:.{decimals}f}]"


def _mean_interval(cell: Cell | None, decimals: int) -> str:
    if cell is None:
        return "—"
    interval = _interval(cell.summary, decimals)
    return _num(cell.summary.mean, decimals) + ("" if interval == "—" else f" {interval}")


def _interference_section(sweep: Sweep) -> list[str]:
    """The calm -> interfered change of each algorithm's accuracy on every scale run in both."""
    cells = interference_cells(sweep)
    if not cells:
        return []
    d = DECIMALS["accuracy"]
    return [
        "## Calm and interfered",
        "",
        "Tracking accuracy on each scale's calm and interfered scenario (the interfered one trained and "
        "evaluated in its own currents) and the change, interfered minus calm: mean over seeds [95 % "
        "percentile-bootstrap interval of the difference, the two scenarios' seeds resampled "
        "independently; it stays inside [-1, 1]].",
        "",
        _markdown_table(
            ["scale", "algorithm", "seeds (calm, interfered)", "calm", "interfered", "change"],
            [
                [
                    scale,
                    figures.label(algo),
                    f"{calm.summary.n}, {interfered.summary.n}",
                    _mean_interval(calm, d),
                    _mean_interval(interfered, d),
                    f"{change.mean:+.{d}f} {_interval(change, d)}",
                ]
                for scale, algo, calm, interfered, change in cells
            ],
        ),
        "",
    ]


def _span(values: list, decimals: int = 0) -> str:
    """'a' when all values agree, else 'min–max'; counts with thousands separators."""
    values = [v for v in values if v is not None]
    if not values:
        return "—"
    lo, hi = min(values), max(values)

    def fmt(v: float) -> str:
        return f"{v:,.{decimals}f}"

    return fmt(lo) if lo == hi else f"{fmt(lo)}–{fmt(hi)}"


def _markdown_table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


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

CONVERGENCE_CAPTION = (
    "Line: mean over seeds of the training episode return (summed over steps, averaged over AUVs). "
    "Band: 95 % percentile-bootstrap interval over seeds. Episodes are averaged in bins (width in each panel) and "
    f"smoothed with a centred moving average over {SMOOTH_BINS} bins; a curve ends where fewer than "
    f"{MIN_SEEDS} seeds have data; dashed: a single seed (no interval)."
)


def _panel_grid(presets: list[str]) -> list[list[str]]:
    """Rows of conditions × columns of scales, only those with a preset in `presets` (a cell
    inside the grid without runs still gets its panel, saying so)."""
    split = [p.partition("-") for p in presets]
    scales = list(dict.fromkeys(s for s, _, _ in split))
    conditions = [c for c in CONDITIONS if any(k == c for _, _, k in split)]
    conditions += sorted({k for _, _, k in split} - set(conditions))
    return [[f"{s}-{c}" for s in scales] for c in conditions]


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

    interval_note = (
        "Whiskers: 95 % bootstrap interval over seeds (algorithms; each seed's value is the mean over its "
        "final-evaluation episodes) or over episodes (hatched references), inside the quantity's range."
    )
    accuracy = by_scenario("accuracy")
    if accuracy:
        written["accuracy_polar"] = figures.plot_polar_bars(
            accuracy, out / "accuracy_polar", "Tracking accuracy", interval_note
        )
    else:
        notes.append("No run has eval_final.json yet: the accuracy and communication figures are not drawn.")
    comm = [
        ("beacon delivery ratio", by_scenario("delivery_ratio")),
        ("bits per AUV per second", by_scenario("bits_per_auv_s")),
    ]
    comm = [(name, v) for name, v in comm if v]
    if comm:
        written["communication"] = figures.plot_grouped_bars(comm, out / "communication", interval_note)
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

    md = _results_markdown(sweep, written, notes, snapshot_lines, agg)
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
    return result


def _setup_table(sweep: Sweep) -> str:
    rows = []
    for preset, algo, runs in sweep.cells():
        complete = [r for r in runs if r.final is not None]
        walls = [r.wall_seconds for r in runs]
        rows.append(
            [
                preset,
                figures.label(algo),
                f"{len(complete)} of {len(runs)}",
                _span([r.meta.get("trainer", {}).get("total_env_steps") for r in runs]),
                _span([r.final.get("checkpoint_env_steps") for r in complete]),
                _span([len(r.returns) for r in runs]),
                _span([r.meta.get("trainer", {}).get("num_envs") for r in runs]),
                _span([r.scenario.get("episode", {}).get("max_steps") for r in runs]),
                _span([len(r.final["metrics"]["accuracy"]) for r in complete]),
                "not recorded"
                if all(w is None for w in walls)
                else _span([None if w is None else w / 60.0 for w in walls], 1) + " min",
            ]
        )
    header = [
        "scenario",
        "algorithm",
        "complete seeds",
        "env-step budget",
        "env steps at final evaluation",
        "training episodes",
        "parallel envs",
        "steps per episode",
        "final-evaluation episodes",
        "wall time per seed",
    ]
    return _markdown_table(header, rows)


def _results_markdown(
    sweep: Sweep,
    written: dict[str, list[Path]],
    notes: list[str],
    snapshot_lines: list[str],
    agg: aggregate.Aggregate | None = None,
) -> str:
    acc_decimals = DECIMALS["accuracy"]
    lines = [
        f"# Results: sweep `{sweep.root.name}`",
        "",
        "Written by `samarl report` from the run directories of the sweep; every number below is read from "
        "their files (run.json, scenario.json, episodes.jsonl or its summary returns.npz, eval.jsonl, eval_final.json). Intervals: the "
        f"{INTERVAL_NOTE}; over seeds for the algorithms (the value of a seed is the mean over its "
        "final-evaluation episodes) and for references evaluated on every seed's worlds, over episodes "
        "for a reference evaluated once. n is the number of seeds or episodes; with n = 1 there is no "
        "interval (—).",
        "",
        "## Setup",
        "",
        "Ranges (a–b) where seeds differ; a seed is complete when its eval_final.json exists; wall time: "
        "the training's own clock at its last evaluation (eval.jsonl, summed over resumed sittings), else "
        "sweep.json's record.",
        "",
        _setup_table(sweep),
        "",
    ]
    incomplete = [r for r in sweep.runs if r.final is None]
    if incomplete:
        lines += [
            "Runs without eval_final.json (in the convergence figure, not in the tables): "
            + ", ".join(f"`{r.path.relative_to(sweep.root).as_posix()}`" for r in incomplete)
            + ".",
            "",
        ]
    if sweep.references:
        presets, policies = sweep.presets(), reference_order(sweep)
        described = []
        for preset in presets:
            for policy in policies:
                refs = [r for r in sweep.references if r.policy == policy and r.preset == preset]
                if refs:
                    episodes = _span([len(r.final["metrics"]["accuracy"]) for r in refs])
                    seeds = [r.seed for r in refs if r.seed is not None]
                    where = f"{len(seeds)} seeds' worlds × {episodes} episodes" if seeds else f"{episodes} episodes"
                    described.append(f"{policy} on {preset} ({where})")
        lines += ["References: " + ", ".join(described) + ".", ""]
    short = seed_shortfalls(sweep)
    if short:
        lines += [
            f"Seeds: every cell should have {SEED_GOAL} complete seeds and the headline scenarios "
            f"({', '.join(HEADLINE_SCENARIOS)}) {HEADLINE_SEEDS}; short of that: " + "; ".join(short) + ".",
            "",
        ]
    for note in notes:
        lines += [note, ""]

    lines += ["## Figures", ""]
    captions = {
        "convergence": "Convergence: average training episode return against training episodes, one panel per "
        "scenario (calm row, interfered row). " + CONVERGENCE_CAPTION,
        "convergence_beyond": "Convergence on the scenarios beyond the paper's six, drawn the same way.",
        "accuracy_polar": "Tracking accuracy per algorithm and scenario as a circular bar chart (the table below "
        "has the numbers); radial whiskers: 95 % interval.",
        "performance_profile": "Performance profiles across scenarios: the share of seeds × scenarios whose "
        "accuracy is above each threshold (section Across scenarios).",
        "communication": "Beacon delivery ratio and bits per AUV per second per algorithm and scenario; error "
        "bars: 95 % interval.",
    }
    for key, caption in captions.items():
        if key in written:
            png, pdf = written[key]
            lines.append(f"- [{png.name}]({png.name}) ([PDF]({pdf.name})): {caption}")
    lines += ["", "## Tracking accuracy", ""]
    rows = [
        [
            preset,
            figures.label(name),
            _num(c.summary.mean, acc_decimals),
            _interval(c.summary, acc_decimals),
            str(c.summary.n),
            c.over,
        ]
        for preset, name, c in table_rows(sweep, "accuracy")
    ]
    lines += [
        _markdown_table(["scenario", "policy", "tracking accuracy", "95 % interval", "n", "interval over"], rows)
        if rows
        else "No final evaluation yet.",
        "",
    ]

    if agg is not None:
        lines += ["## Across scenarios", "", *aggregate.markdown(agg, figures.label), ""]

    conv = convergence_cells(sweep)
    if conv:
        lines += [
            "## Convergence",
            "",
            f"When a run's in-training accuracy (deterministic policy, eval.jsonl) first reaches "
            f"{CONVERGED_SHARE:.0%} of its last evaluation's: in environment steps (summed over the "
            "training worlds) and in episodes, one episode being one world's episode of the preset's "
            "length (env steps / steps per episode). Mean over seeds [95 % interval]; a curve is only "
            "as fine as its evaluation interval.",
            "",
            _markdown_table(
                ["scenario", "algorithm", "seeds", "env steps", "episodes", "last in-training accuracy"],
                [
                    [
                        preset,
                        figures.label(algo),
                        str(steps.summary.n),
                        _mean_interval(steps, 0),
                        _mean_interval(episodes, 0),
                        _mean_interval(final, DECIMALS["accuracy"]),
                    ]
                    for preset, algo, steps, episodes, final in conv
                ],
            ),
            "",
        ]

    lines += _interference_section(sweep)
    lines += [
        "## Other metrics",
        "",
        "Mean [95 % interval]; coverage, distance error and accuracy are over the second half of each episode.",
        "",
    ]
    others = [m for m in METRICS if m[0] != "accuracy"]
    keyed = {m: {(p, n): c for p, n, c in table_rows(sweep, m)} for m, _, _ in others}
    rows = []
    for preset, name, c in table_rows(sweep, "accuracy"):
        rows.append(
            [preset, figures.label(name), str(c.summary.n), c.over]
            + [_mean_interval(keyed[m].get((preset, name)), d) for m, _, d in others]
        )
    lines += [
        _markdown_table(["scenario", "policy", "n", "over"] + [t for _, t, _ in others], rows)
        if rows
        else "No final evaluation yet.",
        "",
    ]

    lines += [
        "## Final return",
        "",
        "Evaluation return: the deterministic policy in the final evaluation (eval_final.json `return`). "
        f"Training return: the mean over each seed's last {LAST_SHARE:.0%} of training episodes "
        "(stochastic policy), then over seeds.",
        "",
    ]
    eval_ret = {(p, n): c for p, n, c in table_rows(sweep, "return")}
    rows = []
    for preset in sweep.presets():
        for algo in sweep.algorithms():
            runs = sweep.cell(algo, preset)
            if not runs:
                continue
            tails = [
                float(r.returns[-max(1, int(round(LAST_SHARE * len(r.returns)))) :].mean())
                for r in runs
                if len(r.returns)
            ]
            train_cell = Cell(interval(tails, "return"), "seeds", tails) if tails else None
            ec = eval_ret.get((preset, algo))
            rows.append(
                [
                    preset,
                    figures.label(algo),
                    _mean_interval(ec, DECIMALS["return"]),
                    "—" if ec is None else str(ec.summary.n),
                    _mean_interval(train_cell, DECIMALS["return"]),
                    str(len(tails)),
                ]
            )
        for policy in reference_order(sweep):
            ec = reference_cell(sweep, policy, preset, "return")
            if ec is not None:
                rows.append(
                    [
                        preset,
                        figures.label(policy),
                        _mean_interval(ec, DECIMALS["return"]),
                        f"{ec.summary.n} {ec.over}",
                        "—",
                        "—",
                    ]
                )
    lines += [
        _markdown_table(
            ["scenario", "policy", "evaluation return", "n (evaluation)", "training return", "n (training)"], rows
        ),
        "",
    ]

    lines += ["## 3-D snapshots", ""] + snapshot_lines + [""]
    return "\n".join(lines)


__all__ = ["ReportError", "load_sweep", "write_report", "convergence_curve", "binned", "smoothed", "bin_width"]
