"""`results.md` of `samarl report`: one function per section, each a list of lines.

Every number comes from the cells of samarl.experiments.report_cells and the aggregate of
samarl.experiments.aggregate; this module only lays them out.
"""

from __future__ import annotations

import math
from pathlib import Path

from samarl.experiments import aggregate
from samarl.experiments.report_cells import (
    CONVERGED_SHARE,
    DECIMALS,
    HEADLINE_SCENARIOS,
    HEADLINE_SEEDS,
    LAST_SHARE,
    METRICS,
    MIN_SEEDS,
    SEED_GOAL,
    SMOOTH_BINS,
    Cell,
    algorithm_cell,
    convergence_cells,
    interference_cells,
    reference_cell,
    reference_order,
    seed_shortfalls,
    table_rows,
)
from samarl.experiments.stats import INTERVAL_NOTE, Summary, interval
from samarl.experiments.sweep_reader import Sweep
from samarl.viz import figures

CONVERGENCE_CAPTION = (
    "Line: mean over seeds of the training episode return (summed over steps, averaged over AUVs). "
    "Band: 95 % percentile-bootstrap interval over seeds. Episodes are averaged in bins (width in each panel) and "
    f"smoothed with a centred moving average over {SMOOTH_BINS} bins; a curve ends where fewer than "
    f"{MIN_SEEDS} seeds have data; dashed: a single seed (no interval)."
)

FIGURE_CAPTIONS = {
    "convergence": "Convergence: average training episode return against training episodes, one panel per "
    "scenario (calm row, interfered row). " + CONVERGENCE_CAPTION,
    "convergence_beyond": "Convergence on the scenarios beyond the paper's six, drawn the same way.",
    "accuracy_polar": "Tracking accuracy per algorithm and scenario as a circular bar chart (the table below "
    "has the numbers); radial whiskers: 95 % interval.",
    "accuracy_collisions": "Tracking accuracy against collisions per scenario, one point per algorithm "
    "(mean over seeds) with both 95 % intervals: the accuracy does not count collisions, and a learner can "
    "buy one with the other (up and to the left is better on both).",
    "performance_profile": "Performance profiles across scenarios: the share of seeds × scenarios whose "
    "accuracy is above each threshold (section Across scenarios).",
    "communication": "Beacon delivery ratio and bits per AUV per second per algorithm and scenario; error "
    "bars: 95 % interval.",
}

NO_FINAL = "No final evaluation yet."


# ------------------------------------------------------------------------------ formatting


def _num(x: float, decimals: int) -> str:
    return "—" if not math.isfinite(x) else f"{x:.{decimals}f}"


def format_interval(s: Summary, decimals: int, signed: bool = False) -> str:
    """'[low, high]', or '—' where there is no interval (one seed or episode); `signed` writes the
    sign of each end (for differences)."""
    if s.n < 2 or not (math.isfinite(s.low) and math.isfinite(s.high)):
        return "—"
    f = f"+.{decimals}f" if signed else f".{decimals}f"
    return f"[{s.low:{f}}, {s.high:{f}}]"


def _mean_interval(cell: Cell | None, decimals: int) -> str:
    if cell is None:
        return "—"
    interval = format_interval(cell.summary, decimals)
    return _num(cell.summary.mean, decimals) + ("" if interval == "—" else f" {interval}")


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


# ------------------------------------------------------------------------------ sections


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


def _intro(sweep: Sweep) -> list[str]:
    return [
        f"# Results: sweep `{sweep.root.name}`",
        "",
        "Written by `samarl report` from the run directories of the sweep; every number below is read from "
        "their files (run.json, scenario.json, episodes.jsonl or its summary returns.npz, eval.jsonl, eval_final.json). Intervals: the "
        f"{INTERVAL_NOTE}; over seeds for the algorithms (the value of a seed is the mean over its "
        "final-evaluation episodes) and for references evaluated on every seed's worlds, over episodes "
        "for a reference evaluated once. n is the number of seeds or episodes; with n = 1 there is no "
        "interval (—).",
        "",
    ]


def _references_line(sweep: Sweep) -> str:
    described = []
    for preset in sweep.presets():
        for policy in reference_order(sweep):
            refs = [r for r in sweep.references if r.policy == policy and r.preset == preset]
            if refs:
                episodes = _span([len(r.final["metrics"]["accuracy"]) for r in refs])
                seeds = [r.seed for r in refs if r.seed is not None]
                where = f"{len(seeds)} seeds' worlds × {episodes} episodes" if seeds else f"{episodes} episodes"
                described.append(f"{policy} on {preset} ({where})")
    return "References: " + ", ".join(described) + "."


def _setup_section(sweep: Sweep, notes: list[str]) -> list[str]:
    lines = [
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
        lines += [_references_line(sweep), ""]
    short = seed_shortfalls(sweep)
    if short:
        lines += [
            f"Seeds: every cell should have {SEED_GOAL} complete seeds and the headline scenarios "
            f"({', '.join(HEADLINE_SCENARIOS)}) {HEADLINE_SEEDS}; short of that: " + "; ".join(short) + ".",
            "",
        ]
    for note in notes:
        lines += [note, ""]
    return lines


def _figures_section(written: dict[str, list[Path]]) -> list[str]:
    lines = ["## Figures", ""]
    for key, caption in FIGURE_CAPTIONS.items():
        if key in written:
            png, pdf = written[key]
            lines.append(f"- [{png.name}]({png.name}) ([PDF]({pdf.name})): {caption}")
    return lines + [""]


def _accuracy_section(sweep: Sweep) -> list[str]:
    d = DECIMALS["accuracy"]
    rows = [
        [preset, figures.label(name), _num(c.summary.mean, d), format_interval(c.summary, d), str(c.summary.n), c.over]
        for preset, name, c in table_rows(sweep, "accuracy")
    ]
    header = ["scenario", "policy", "tracking accuracy", "95 % interval", "n", "interval over"]
    return ["## Tracking accuracy", "", _markdown_table(header, rows) if rows else NO_FINAL, ""]


def _across_section(agg: aggregate.Aggregate | None) -> list[str]:
    if agg is None:
        return []
    return ["## Across scenarios", "", *aggregate.markdown(agg, figures.label), ""]


def _convergence_section(sweep: Sweep) -> list[str]:
    conv = convergence_cells(sweep)
    if not conv:
        return []
    rows = [
        [
            preset,
            figures.label(algo),
            str(steps.summary.n),
            _mean_interval(steps, 0),
            _mean_interval(episodes, 0),
            _mean_interval(final, DECIMALS["accuracy"]),
        ]
        for preset, algo, steps, episodes, final in conv
    ]
    header = ["scenario", "algorithm", "seeds", "env steps", "episodes", "last in-training accuracy"]
    return [
        "## Convergence",
        "",
        f"When a run's in-training accuracy (deterministic policy, eval.jsonl) first reaches "
        f"{CONVERGED_SHARE:.0%} of its last evaluation's: in environment steps (summed over the "
        "training worlds) and in episodes, one episode being one world's episode of the preset's "
        "length (env steps / steps per episode). Mean over seeds [95 % interval]; a curve is only "
        "as fine as its evaluation interval.",
        "",
        _markdown_table(header, rows),
        "",
    ]


def _interference_section(sweep: Sweep) -> list[str]:
    """The calm -> interfered change of each algorithm's accuracy on every scale run in both."""
    cells = interference_cells(sweep)
    if not cells:
        return []
    d = DECIMALS["accuracy"]
    rows = [
        [
            scale,
            figures.label(algo),
            f"{calm.summary.n}, {interfered.summary.n}",
            _mean_interval(calm, d),
            _mean_interval(interfered, d),
            f"{change.mean:+.{d}f} {format_interval(change, d, signed=True)}",
        ]
        for scale, algo, calm, interfered, change in cells
    ]
    header = ["scale", "algorithm", "seeds (calm, interfered)", "calm", "interfered", "change"]
    return [
        "## Calm and interfered",
        "",
        "Tracking accuracy on each scale's calm and interfered scenario (the interfered one trained and "
        "evaluated in its own currents) and the change, interfered minus calm: mean over seeds [95 % "
        "percentile-bootstrap interval of the difference, the two scenarios' seeds resampled "
        "independently; it stays inside [-1, 1]].",
        "",
        _markdown_table(header, rows),
        "",
    ]


def _other_metrics_section(sweep: Sweep) -> list[str]:
    others = [m for m in METRICS if m[0] != "accuracy"]
    keyed = {m: {(p, n): c for p, n, c in table_rows(sweep, m)} for m, _, _ in others}
    rows = [
        [preset, figures.label(name), str(c.summary.n), c.over]
        + [_mean_interval(keyed[m].get((preset, name)), d) for m, _, d in others]
        for preset, name, c in table_rows(sweep, "accuracy")
    ]
    header = ["scenario", "policy", "n", "over"] + [t for _, t, _ in others]
    return [
        "## Other metrics",
        "",
        "Mean [95 % interval]; coverage, distance error and accuracy are over the second half of each episode.",
        "",
        _markdown_table(header, rows) if rows else NO_FINAL,
        "",
    ]


def _training_return_cell(sweep: Sweep, algo: str, preset: str) -> tuple[Cell | None, int]:
    """The mean over each seed's last LAST_SHARE of training episodes, then over seeds."""
    tails = [
        float(r.returns[-max(1, int(round(LAST_SHARE * len(r.returns)))) :].mean())
        for r in sweep.cell(algo, preset)
        if len(r.returns)
    ]
    return (Cell(interval(tails, "return"), "seeds", tails) if tails else None), len(tails)


def _final_return_section(sweep: Sweep) -> list[str]:
    d = DECIMALS["return"]
    eval_ret = {(p, n): c for p, n, c in table_rows(sweep, "return")}
    rows = []
    for preset in sweep.presets():
        for algo in sweep.algorithms():
            if not sweep.cell(algo, preset):
                continue
            train_cell, n_train = _training_return_cell(sweep, algo, preset)
            ec = eval_ret.get((preset, algo))
            rows.append(
                [
                    preset,
                    figures.label(algo),
                    _mean_interval(ec, d),
                    "—" if ec is None else str(ec.summary.n),
                    _mean_interval(train_cell, d),
                    str(n_train),
                ]
            )
        for policy in reference_order(sweep):
            ec = reference_cell(sweep, policy, preset, "return")
            if ec is not None:
                rows.append(
                    [preset, figures.label(policy), _mean_interval(ec, d), f"{ec.summary.n} {ec.over}", "—", "—"]
                )
    header = ["scenario", "policy", "evaluation return", "n (evaluation)", "training return", "n (training)"]
    return [
        "## Final return",
        "",
        "Evaluation return: the deterministic policy in the final evaluation (eval_final.json `return`). "
        f"Training return: the mean over each seed's last {LAST_SHARE:.0%} of training episodes "
        "(stochastic policy), then over seeds.",
        "",
        _markdown_table(header, rows),
        "",
    ]


# The reward's terms in the order of samarl.env.reward (the scene critic's, then the general one's).
RETURN_TERMS = ("track", "vel", "approach", "form", "smooth", "safety")


def _scaled(cell: Cell | None, weight: float) -> Cell | None:
    """A cell of `weight` x the metric: mean and interval scale with a weight >= 0."""
    if cell is None:
        return None
    s = cell.summary
    return Cell(
        Summary(weight * s.mean, weight * s.low, weight * s.high, s.n), cell.over, [weight * v for v in cell.values]
    )


def _preset_weights(sweep: Sweep, preset: str) -> dict[str, float] | None:
    """{term: weight} of the preset's reward, from the scenario.json of one of its runs."""
    for run in sweep.runs:
        if run.preset == preset and "reward" in run.scenario:
            reward = run.scenario["reward"]
            if all(f"w_{t}" in reward for t in RETURN_TERMS):
                return {t: float(reward[f"w_{t}"]) for t in RETURN_TERMS}
    return None


def _return_terms_section(sweep: Sweep) -> list[str]:
    d = DECIMALS["return"]
    rows, weights_seen = [], {}
    for preset in sweep.presets():
        weights = _preset_weights(sweep, preset)
        if weights is None:
            continue
        weights_seen[preset] = weights
        names = [(a, algorithm_cell) for a in sweep.algorithms()] + [
            (p, reference_cell) for p in reference_order(sweep)
        ]
        for name, cell_of in names:
            ret = cell_of(sweep, name, preset, "return")
            if ret is None:
                continue
            terms = [_scaled(cell_of(sweep, name, preset, f"reward_{t}"), weights[t]) for t in RETURN_TERMS]
            rows.append(
                [preset, figures.label(name), f"{ret.summary.n} {ret.over}", _mean_interval(ret, d)]
                + [_mean_interval(c, d) for c in terms]
            )
    if not rows:
        return []
    distinct = {tuple(w.items()) for w in weights_seen.values()}
    if len(distinct) == 1:
        w = next(iter(weights_seen.values()))
        said = "the weights: " + ", ".join(f"{t} {w[t]:g}" for t in RETURN_TERMS)
    else:
        said = "the weights: " + "; ".join(
            f"{p}: " + ", ".join(f"{t} {w[t]:g}" for t in RETURN_TERMS) for p, w in weights_seen.items()
        )
    header = ["scenario", "policy", "n", "evaluation return"] + [f"{t} (weighted)" for t in RETURN_TERMS]
    return [
        "## The return's terms",
        "",
        "The final evaluation's return split into the reward's terms, each its weight times its sum over "
        f"the episode (averaged over AUVs), so that the terms add up to the return ({said}). "
        "Where two policies' returns and accuracies rank them differently, this table says which term does it.",
        "",
        _markdown_table(header, rows),
        "",
    ]


def results_markdown(
    sweep: Sweep,
    written: dict[str, list[Path]],
    notes: list[str],
    snapshot_lines: list[str],
    agg: aggregate.Aggregate | None = None,
) -> str:
    """results.md: setup, figures, accuracy, across scenarios, convergence, calm and interfered,
    the other metrics, returns and their terms, and the 3-D snapshots (`written`: the figures drawn; `notes`: what
    the report could not draw; `snapshot_lines`: one line per scale)."""
    lines = (
        _intro(sweep)
        + _setup_section(sweep, notes)
        + _figures_section(written)
        + _accuracy_section(sweep)
        + _across_section(agg)
        + _convergence_section(sweep)
        + _interference_section(sweep)
        + _other_metrics_section(sweep)
        + _final_return_section(sweep)
        + _return_terms_section(sweep)
        + ["## 3-D snapshots", ""]
        + snapshot_lines
        + [""]
    )
    return "\n".join(lines)
