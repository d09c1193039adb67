"""`samarl report DIR`: the figures and results tables of a sweep directory (docs/environment.md: Metrics).

Layout read (every number in the report comes from these files):

    DIR/ALGO/PRESET/seedS/run.json           trainer config, algorithm and hyperparameters, preset
    DIR/ALGO/PRESET/seedS/scenario.json      the resolved scenario
    DIR/ALGO/PRESET/seedS/episodes.jsonl     one line per finished training episode ("episode", "return", ...)
    DIR/ALGO/PRESET/seedS/eval_final.json    the final evaluation, when the run is complete:
        {"episodes": E, "seed": s, "checkpoint_env_steps": n,
         "metrics": {name: [E floats]}, "summary": {name: {"mean", "lo", "hi", "n"}}}
    DIR/ALGO/PRESET/seedS/trajectories.npz   recorded evaluation episodes, time first (optional)
    DIR/_reference/POLICY/PRESET/eval_final.json   non-learning references (scripted, random)
    DIR/sweep.json                           the sweep's record; a run's "seconds" there is its wall time

Written to the output folder (default DIR/report): convergence, accuracy_polar, communication
and one snapshot_SCALE figure per scale, each as PNG and PDF, `results.md` and `results.json`.
How curves are binned and intervals computed: docs/pipeline-report.md.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from samarl.experiments.stats import Summary, mean_ci
from samarl.viz import figures
from samarl.viz.figures import Bar, Curve, Panel

PAPER_SCALES = ("4v2", "6v3", "12v4")
CONDITIONS = ("calm", "interfered")
REFERENCE_DIR = "_reference"
TARGET_BINS = 100  # the convergence grid has about this many bins over the longest run of a panel
SMOOTH_BINS = 5  # centred moving average over this many bins
MIN_SEEDS = 2  # a convergence curve with an interval needs at least this many seeds in a bin
LAST_SHARE = 0.1  # "final training return": the mean over each seed's last 10 % of episodes

# (key in MetricTracker.summarize, column title, decimals in the tables)
METRICS = (
    ("accuracy", "tracking accuracy", 3),
    ("coverage", "target coverage", 3),
    ("distance_error_m", "distance error [m]", 1),
    ("min_spacing_m", "min spacing [m]", 1),
    ("collisions", "collisions / episode", 2),
    ("delivery_ratio", "beacon delivery ratio", 3),
    ("bits_per_auv_s", "bits / AUV / s", 1),
)
DECIMALS = {key: d for key, _, d in METRICS} | {"return": 2}


class ReportError(ValueError):
    """A sweep directory that cannot be reported: the message names the path and what was expected."""


# ------------------------------------------------------------------------------ reading


@dataclasses.dataclass
class Run:
    algorithm: str
    preset: str
    seed: int
    path: Path
    meta: dict[str, Any]  # run.json
    scenario: dict[str, Any]  # scenario.json
    returns: np.ndarray  # [episodes] training episode returns in episode order
    final: dict[str, Any] | None  # eval_final.json; None while the run is incomplete
    wall_seconds: float | None = None  # from DIR/sweep.json where its entry of the run records "seconds"


@dataclasses.dataclass
class Reference:
    policy: str
    preset: str
    path: Path
    final: dict[str, Any]


@dataclasses.dataclass
class Sweep:
    root: Path
    runs: list[Run]
    references: list[Reference]

    def algorithms(self) -> list[str]:
        return figures.algorithm_order({r.algorithm for r in self.runs})

    def presets(self) -> list[str]:
        return preset_order({r.preset for r in self.runs} | {r.preset for r in self.references})

    def cell(self, algorithm: str, preset: str) -> list[Run]:
        return sorted((r for r in self.runs if r.algorithm == algorithm and r.preset == preset), key=lambda r: r.seed)

    def cells(self):
        """(preset, algorithm, runs by seed) for every pair that has runs, presets first."""
        for preset in self.presets():
            for algo in self.algorithms():
                runs = self.cell(algo, preset)
                if runs:
                    yield preset, algo, runs


def normalize_preset(name: str) -> str:
    """A bare scale ('4v2') means '4v2-calm', as everywhere else in samarl."""
    return name if "-" in name else f"{name}-calm"


def preset_order(names) -> list[str]:
    """The paper's six scenarios (calm row, then interfered), then any others by name."""
    paper = [f"{s}-{c}" for c in CONDITIONS for s in PAPER_SCALES]
    return [p for p in paper if p in names] + sorted(set(names) - set(paper))


def _read_json(path: Path, expected: str) -> Any:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise ReportError(f"{path}: missing; expected {expected}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ReportError(f"{path}: not valid JSON ({exc}); expected {expected}") from None


def _read_episodes(path: Path) -> np.ndarray:
    """Training episode returns in episode order; no file yet means no finished episode yet. An
    unterminated last line is a write in progress and is left out; any other bad line is an error."""
    if not path.exists():
        return np.zeros(0)
    text = path.read_text()
    lines = text.split("\n")
    if lines and not text.endswith("\n"):
        lines = lines[:-1]
    records = []
    for k, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
            records.append((int(rec["episode"]), float(rec["return"])))
        except (json.JSONDecodeError, KeyError, TypeError, ValueError):
            raise ReportError(
                f"{path} line {k}: expected a JSON object with numeric 'episode' and 'return', got {line[:80]!r}"
            ) from None
    records.sort()
    return np.array([ret for _, ret in records], dtype=float)


FINAL_FORMAT = (
    '{"episodes": E, "seed": s, "checkpoint_env_steps": n, "metrics": {name: [E floats]}, '
    '"summary": {...}} with metrics.accuracy'
)


def _validate_final(path: Path, data: Any) -> dict[str, Any]:
    expected = FINAL_FORMAT
    if not isinstance(data, dict) or not isinstance(data.get("metrics"), dict):
        raise ReportError(f"{path}: expected {expected}")
    for name, values in data["metrics"].items():
        if (
            not isinstance(values, list)
            or not values
            or not all(isinstance(v, (int, float)) or v is None for v in values)
        ):
            raise ReportError(f"{path}: metrics.{name} must be a non-empty list of numbers; expected {expected}")
        if "episodes" in data and len(values) != data["episodes"]:
            raise ReportError(f"{path}: metrics.{name} has {len(values)} values for episodes={data['episodes']}")
    if "accuracy" not in data["metrics"]:
        raise ReportError(f"{path}: metrics.accuracy is missing; expected {expected}")
    return data


def _load_run(algorithm: str, preset_dir: Path, seed: int, path: Path) -> Run:
    meta = _read_json(path / "run.json", "the run's metadata written by the trainer")
    if not isinstance(meta, dict):
        raise ReportError(f"{path / 'run.json'}: expected a JSON object")
    if meta.get("algorithm", algorithm) != algorithm:
        raise ReportError(
            f"{path / 'run.json'}: algorithm {meta['algorithm']!r} does not match its folder {algorithm!r}"
        )
    preset = normalize_preset(preset_dir.name)
    if "preset" in meta and normalize_preset(str(meta["preset"])) != preset:
        raise ReportError(
            f"{path / 'run.json'}: preset {meta['preset']!r} does not match its folder {preset_dir.name!r}"
        )
    scenario = _read_json(path / "scenario.json", "the resolved scenario configuration")
    final_path = path / "eval_final.json"
    final = _validate_final(final_path, _read_json(final_path, FINAL_FORMAT)) if final_path.exists() else None
    return Run(algorithm, preset, seed, path, meta, scenario, _read_episodes(path / "episodes.jsonl"), final)


def _subdirs(path: Path) -> list[Path]:
    return sorted(p for p in path.iterdir() if p.is_dir() and not p.name.startswith("."))


def _sweep_seconds(root: Path) -> dict[str, float]:
    """{run path relative to root: wall seconds} from the sweep's own record, DIR/sweep.json
    (`runs`: [{"path", "seconds", ...}]), for the runs whose entry has "seconds"."""
    path = root / "sweep.json"
    if not path.exists():
        return {}
    data = _read_json(path, 'the sweep record {"grid": ..., "runs": [{"path": ..., ...}]}')
    runs = data.get("runs") if isinstance(data, dict) else None
    if not isinstance(runs, list):
        raise ReportError(f"{path}: expected an object with a list 'runs'")
    return {
        Path(e["path"]).as_posix(): float(e["seconds"])
        for e in runs
        if isinstance(e, dict) and isinstance(e.get("path"), str) and isinstance(e.get("seconds"), (int, float))
    }


def load_sweep(root: str | os.PathLike, skip: str | os.PathLike | None = None) -> Sweep:
    """Read every run under `root` (`skip`: a folder to leave out, the report's own output)."""
    root = Path(root)
    layout = "DIR/ALGO/PRESET/seedS/ holding run.json, scenario.json and episodes.jsonl"
    if not root.is_dir():
        raise ReportError(f"{root}: not a directory; expected a sweep directory {layout}")
    skip = Path(skip).resolve() if skip is not None else None
    runs: list[Run] = []
    for algo_dir in _subdirs(root):
        if algo_dir.name.startswith("_") or algo_dir.resolve() == skip:
            continue
        for preset_dir in _subdirs(algo_dir):
            for seed_dir in _subdirs(preset_dir):
                m = re.fullmatch(r"seed(\d+)", seed_dir.name)
                if m:
                    runs.append(_load_run(algo_dir.name, preset_dir, int(m[1]), seed_dir))
    if not runs:
        raise ReportError(f"{root}: no training runs found; expected {layout}")
    for run, seconds in _sweep_seconds(root).items():
        for r in runs:
            if r.path.relative_to(root).as_posix() == run:
                r.wall_seconds = seconds
    references: list[Reference] = []
    ref_root = root / REFERENCE_DIR
    if ref_root.is_dir():
        for policy_dir in _subdirs(ref_root):
            for preset_dir in _subdirs(policy_dir):
                path = preset_dir / "eval_final.json"
                if path.exists():
                    final = _validate_final(path, _read_json(path, FINAL_FORMAT))
                    references.append(Reference(policy_dir.name, normalize_preset(preset_dir.name), path, final))
    return Sweep(root, runs, references)


# ------------------------------------------------------------------------------ numbers


def _finite_mean(values) -> float:
    x = np.asarray([np.nan if v is None else v for v in values], dtype=float)
    x = x[np.isfinite(x)]
    return float(x.mean()) if len(x) else float("nan")


def per_seed(runs: list[Run], metric: str) -> list[float]:
    """One value per complete seed: the mean over its final-evaluation episodes."""
    return [
        _finite_mean(r.final["metrics"][metric]) for r in runs if r.final is not None and metric in r.final["metrics"]
    ]


@dataclasses.dataclass(frozen=True)
class Cell:
    """A metric of one policy on one scenario: mean and 95 % t-interval over `over`."""

    summary: Summary
    over: str  # "seeds" (algorithms) or "episodes" (references: a single evaluation)
    values: list[float]  # the per-seed (or per-episode) values the summary is of

    @property
    def bar(self) -> Bar:
        return Bar(self.summary.mean, self.summary.low, self.summary.high)


def algorithm_cell(sweep: Sweep, algorithm: str, preset: str, metric: str) -> Cell | None:
    values = per_seed(sweep.cell(algorithm, preset), metric)
    return Cell(mean_ci(values), "seeds", values) if values else None


def reference_cell(sweep: Sweep, policy: str, preset: str, metric: str) -> Cell | None:
    for ref in sweep.references:
        if ref.policy == policy and ref.preset == preset and metric in ref.final["metrics"]:
            values = [float("nan") if v is None else float(v) for v in ref.final["metrics"][metric]]
            return Cell(mean_ci(values), "episodes", values)
    return None


def reference_order(sweep: Sweep) -> list[str]:
    """scripted, random, then any other reference policy by name."""
    names = {r.policy for r in sweep.references}
    known = [n for n in figures.REFERENCE_LABELS if n in names]
    return known + sorted(names - set(known))


def table_rows(sweep: Sweep, metric: str) -> list[tuple[str, str, Cell]]:
    """(scenario, policy, cell) for every algorithm and reference with a value, in report order."""
    policies = reference_order(sweep)
    rows = []
    for preset in sweep.presets():
        for algo in sweep.algorithms():
            cell = algorithm_cell(sweep, algo, preset, metric)
            if cell is not None:
                rows.append((preset, algo, cell))
        for policy in policies:
            cell = reference_cell(sweep, policy, preset, metric)
            if cell is not None:
                rows.append((preset, policy, cell))
    return rows


def bin_width(max_episodes: int) -> int:
    return max(1, math.ceil(max_episodes / TARGET_BINS))


def binned(returns: np.ndarray, width: int) -> np.ndarray:
    """Mean return of each full bin of `width` consecutive episodes ([len // width])."""
    k = len(returns) // width
    return returns[: k * width].reshape(k, width).mean(axis=1)


def smoothed(y: np.ndarray, window: int = SMOOTH_BINS) -> np.ndarray:
    """Centred moving average; near the ends the window shrinks to the bins that exist."""
    if len(y) == 0:
        return y
    h = window // 2
    c = np.concatenate([[0.0], np.cumsum(y)])
    k = np.arange(len(y))
    lo, hi = np.maximum(k - h, 0), np.minimum(k + h + 1, len(y))
    return (c[hi] - c[lo]) / (hi - lo)


def convergence_curve(seed_returns: list[np.ndarray], width: int) -> Curve | None:
    """Bin and smooth each seed, then mean and 95 % t-interval over seeds per bin. The curve ends
    at the last bin that at least MIN_SEEDS seeds reach; a single seed gives its own line, no band."""
    per = [smoothed(binned(r, width)) for r in seed_returns]
    per = [p for p in per if len(p)]
    if not per:
        return None
    if len(per) == 1:
        x = (np.arange(len(per[0])) + 0.5) * width
        return Curve(x, per[0], per[0], per[0], 1)
    n_bins = sorted((len(p) for p in per), reverse=True)[MIN_SEEDS - 1]
    summaries = [mean_ci([p[k] for p in per if len(p) > k]) for k in range(n_bins)]
    x = (np.arange(n_bins) + 0.5) * width
    return Curve(
        x,
        np.array([s.mean for s in summaries]),
        np.array([s.low for s in summaries]),
        np.array([s.high for s in summaries]),
        len(per),
    )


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


def _snapshot_run(sweep: Sweep, scale: str) -> Run | None:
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
    if not np.allclose(env.auv.pos.cpu().numpy(), traj["auv_pos"][0], atol=1e-3):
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
    "Band: 95 % Student-t interval over seeds. Episodes are averaged in bins (width in each panel) and "
    f"smoothed with a centred moving average over {SMOOTH_BINS} bins; a curve ends where fewer than "
    f"{MIN_SEEDS} seeds have data; dashed: a single seed (no interval)."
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

    # (a) convergence: the paper's six panels, presets beyond them in a second figure
    paper_rows = [[f"{s}-{c}" for s in PAPER_SCALES] for c in CONDITIONS]
    written["convergence"] = figures.plot_convergence(
        convergence_panels(sweep, paper_rows), out / "convergence", CONVERGENCE_CAPTION
    )
    beyond = [
        p for p in preset_order({r.preset for r in sweep.runs}) if p not in {q for row in paper_rows for q in row}
    ]
    if beyond:
        scales = list(dict.fromkeys(p.partition("-")[0] for p in beyond))
        rows = [[f"{s}-{c}" for s in scales] for c in CONDITIONS]
        written["convergence_beyond"] = figures.plot_convergence(
            convergence_panels(sweep, rows), out / "convergence_beyond", CONVERGENCE_CAPTION
        )

    # (b) tracking accuracy as a circular bar chart; (c) communication
    def by_scenario(metric: str) -> dict[str, dict[str, Bar]]:
        values: dict[str, dict[str, Bar]] = {}
        for preset, name, cell in table_rows(sweep, metric):
            values.setdefault(preset, {})[name] = cell.bar
        return values

    interval_note = (
        "Whiskers: 95 % t-interval over seeds (algorithms; each seed's value is the mean over its "
        "final-evaluation episodes) or over episodes (hatched references)."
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

    # (d) 3-D snapshots, one per scale
    scales = list(dict.fromkeys(p.partition("-")[0] for p in preset_order({r.preset for r in sweep.runs})))
    snapshot_lines = []
    for scale in scales:
        run = _snapshot_run(sweep, scale)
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

    md = _results_markdown(sweep, written, notes, snapshot_lines)
    written["results.md"] = [write_text_atomic(out / "results.md", md)]
    written["results.json"] = [write_text_atomic(out / "results.json", json.dumps(_results_json(sweep), indent=1))]
    return written


def _results_json(sweep: Sweep) -> dict[str, Any]:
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
                "values": [_json_number(v) for v in cell.values],
            }
    return {"scenarios": out}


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


def _results_markdown(sweep: Sweep, written: dict[str, list[Path]], notes: list[str], snapshot_lines: list[str]) -> str:
    acc_decimals = DECIMALS["accuracy"]
    lines = [
        f"# Results: sweep `{sweep.root.name}`",
        "",
        "Written by `samarl report` from the run directories of the sweep; every number below is read from "
        "their files (run.json, scenario.json, episodes.jsonl, eval_final.json). Intervals are 95 % Student-t "
        "intervals of the mean: over seeds for the algorithms (the value of a seed is the mean over its "
        "final-evaluation episodes), over episodes for the references, which are a single evaluation. "
        "n is the number of seeds or episodes; with n = 1 there is no interval (—).",
        "",
        "## Setup",
        "",
        "Ranges (a–b) where seeds differ; a seed is complete when its eval_final.json exists; wall time "
        "where sweep.json records it.",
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
        refs = sorted(sweep.references, key=lambda r: (presets.index(r.preset), policies.index(r.policy)))
        lines += [
            "References: "
            + ", ".join(f"{r.policy} on {r.preset} ({len(r.final['metrics']['accuracy'])} episodes)" for r in refs)
            + ".",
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
            train_cell = Cell(mean_ci(tails), "seeds", tails) if tails else None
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
                        f"{ec.summary.n} episodes",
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
