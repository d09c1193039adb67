"""The report's 2-D figures (matplotlib): convergence curves, the circular bar chart of tracking
accuracy, grouped bar charts with intervals and accuracy against collisions.

Everything here draws plain numbers handed in by `samarl.experiments.report`; nothing is read
from run directories or computed from episodes here. Every figure is saved as PNG and PDF.
"""

from __future__ import annotations

import dataclasses
import math
import os
import textwrap
from pathlib import Path

from samarl.extras import require

matplotlib = require("matplotlib", "viz", "drawing figures")
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

# The paper's names, SA-MARL first and then the baselines in the paper's order.
ALGORITHM_LABELS = {
    "samarl": "SA-MARL",
    "dsbm": "DSBM",
    "maa3c": "MA-A3C",
    "maac": "MAAC",
    "maddpg": "MADDPG",
    "mappo": "MAPPO",
    "masac": "MASAC",
    "matd3": "MATD3",
}
REFERENCE_LABELS = {"scripted": "scripted (reference)", "random": "random (reference)"}
# SA-MARL is the red curve in the paper; the baselines take the other tab10 colours.
_BASELINE_COLORS = (
    "tab:blue",
    "tab:orange",
    "tab:green",
    "tab:purple",
    "tab:brown",
    "tab:pink",
    "tab:olive",
    "tab:cyan",
    "tab:gray",
)
_REFERENCE_COLORS = {"scripted": "0.15", "random": "0.6"}


def label(name: str) -> str:
    """Display name of an algorithm or a reference policy."""
    algo, at, preset = name.partition("@")  # a policy trained on another scenario, ALGO@PRESET
    if at and algo in ALGORITHM_LABELS:
        return f"{ALGORITHM_LABELS[algo]} ({preset} policy)"
    return ALGORITHM_LABELS.get(name) or REFERENCE_LABELS.get(name) or name


def algorithm_order(names) -> list[str]:
    """The paper's algorithms in the paper's order, then any others alphabetically."""
    known = [n for n in ALGORITHM_LABELS if n in names]
    return known + sorted(set(names) - set(known))


def _with_references(names) -> list[str]:
    """`names` in algorithm_order, the references (scripted, random) last."""
    return algorithm_order(set(names) - set(REFERENCE_LABELS)) + [n for n in REFERENCE_LABELS if n in names]


def colors(names: list[str]) -> dict[str, str]:
    """A fixed colour per name: SA-MARL red, references grey, the rest from tab10."""
    out: dict[str, str] = {}
    k = 0
    for n in names:
        if n == "samarl":
            out[n] = "tab:red"
        elif n in _REFERENCE_COLORS:
            out[n] = _REFERENCE_COLORS[n]
        else:
            out[n] = _BASELINE_COLORS[k % len(_BASELINE_COLORS)]
            k += 1
    return out


def _legend_and_caption(fig, handles, caption: str, ncol: int, legend_right: bool = False) -> None:
    """The one legend above the panels (or right of them) and the caption below, outside the
    axes: `save_figure` crops to everything drawn, so neither can overlap a panel."""
    if handles:
        if legend_right:
            fig.legend(handles=handles, loc="center left", bbox_to_anchor=(1.0, 0.5), frameon=False, fontsize=10)
        else:
            fig.legend(
                handles=handles, loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=ncol, frameon=False, fontsize=10
            )
    if caption:
        width_chars = int(fig.get_figwidth() * 15)
        fig.text(0.5, -0.01, textwrap.fill(caption, width_chars), ha="center", va="top", fontsize=8.5, color="0.25")


def savefig_reproducibly(fig, path: str | os.PathLike, **kwargs) -> None:
    """`fig.savefig` without a creation date in a PDF: a figure drawn again from the same data is
    the same bytes (a report regenerated from the same runs changes no file)."""
    metadata = {"CreationDate": None} if str(path).endswith(".pdf") else None
    fig.savefig(path, metadata=metadata, **kwargs)


def save_figure(fig, stem: str | os.PathLike) -> list[Path]:
    """Write `stem`.png and `stem`.pdf, each through a temporary file and `os.replace`."""
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    paths = []
    for ext in ("png", "pdf"):
        path = stem.with_name(f"{stem.name}.{ext}")
        tmp = stem.with_name(f".{stem.name}.tmp.{ext}")
        savefig_reproducibly(fig, tmp, dpi=130, bbox_inches="tight")
        os.replace(tmp, path)
        paths.append(path)
    plt.close(fig)
    return paths


# ------------------------------------------------------------------------------ convergence


@dataclasses.dataclass(frozen=True)
class Curve:
    """One algorithm in one panel: x [K] training episodes, mean/low/high [K] over `seeds` seeds
    (low = high = mean when only one seed ran)."""

    x: np.ndarray
    mean: np.ndarray
    low: np.ndarray
    high: np.ndarray
    seeds: int


@dataclasses.dataclass(frozen=True)
class Panel:
    title: str
    curves: dict[str, Curve]  # algorithm -> curve; empty: nothing ran for this scenario
    note: str = ""  # shown in the panel: the bin width, or why it is empty


def plot_convergence(panels: list[list[Panel]], stem, caption: str) -> list[Path]:
    """A grid of panels (rows x columns), one legend for all, the caption below."""
    rows, cols = len(panels), len(panels[0])
    names = algorithm_order({n for row in panels for p in row for n in p.curves})
    col = colors(names)
    fig, axes = plt.subplots(rows, cols, figsize=(5.0 * cols, 3.9 * rows), squeeze=False)
    for r, row in enumerate(panels):
        for c, panel in enumerate(row):
            ax = axes[r][c]
            ax.set_title(panel.title, fontsize=11)
            ax.grid(alpha=0.3)
            if not panel.curves:
                ax.text(
                    0.5,
                    0.5,
                    panel.note or "no runs",
                    ha="center",
                    va="center",
                    transform=ax.transAxes,
                    fontsize=10,
                    color="0.4",
                    wrap=True,
                )
                ax.set_xticks([])
                ax.set_yticks([])
                continue
            for name in names:
                curve = panel.curves.get(name)
                if curve is None or len(curve.x) == 0:
                    continue
                single = curve.seeds < 2
                ax.plot(
                    curve.x,
                    curve.mean,
                    color=col[name],
                    lw=1.6,
                    ls="--" if single else "-",
                    zorder=3 if name == "samarl" else 2,
                )
                if not single:
                    ax.fill_between(curve.x, curve.low, curve.high, color=col[name], alpha=0.18, lw=0)
            ax.set_xlabel("training episodes")
            ax.set_ylabel("average episode return")
            ax.set_xlim(left=0)
            if panel.note:
                ax.text(
                    0.99, 0.02, panel.note, ha="right", va="bottom", transform=ax.transAxes, fontsize=7.5, color="0.35"
                )
    fig.tight_layout()
    handles = [matplotlib.lines.Line2D([], [], color=col[n], lw=2, label=label(n)) for n in names]
    _legend_and_caption(fig, handles, caption, ncol=min(len(handles), 8))
    return save_figure(fig, stem)


# ------------------------------------------------------------------------------ bar charts


@dataclasses.dataclass(frozen=True)
class Bar:
    """One bar: the mean and its 95 % interval (nan or infinite bounds: no interval drawn)."""

    mean: float
    low: float
    high: float


def _finite_interval(b: Bar) -> bool:
    return math.isfinite(b.low) and math.isfinite(b.high)


def _patches(names: list[str], col: dict[str, str]) -> list:
    return [
        matplotlib.patches.Patch(
            facecolor=col[n], hatch="//" if n in REFERENCE_LABELS else None, edgecolor="white", label=label(n)
        )
        for n in names
    ]


def plot_polar_bars(values: dict[str, dict[str, Bar]], stem, title: str, caption: str = "") -> list[Path]:
    """A circular bar chart of shares in [0, 1]: one sector per scenario (the keys of `values`),
    in each sector one bar per name (algorithms, then references), a radial whisker for the
    95 % interval. An empty ring in the middle keeps the short bars visible."""
    scenarios = list(values)
    names = _with_references({n for v in values.values() for n in v})
    col = colors(names)
    hole = 0.3
    fig = plt.figure(figsize=(9.0, 8.4))
    ax = fig.add_subplot(projection="polar")
    ax.set_theta_zero_location("N")  # the first scenario starts at the top, then clockwise
    ax.set_theta_direction(-1)
    sector = 2 * math.pi / max(len(scenarios), 1)
    width = 0.82 * sector / max(len(names), 1)
    for s, scenario in enumerate(scenarios):
        start = s * sector + 0.09 * sector
        for k, name in enumerate(names):
            bar = values[scenario].get(name)
            if bar is None or not math.isfinite(bar.mean):
                continue
            theta = start + (k + 0.5) * width
            ax.bar(
                theta,
                bar.mean,
                width=width * 0.92,
                bottom=hole,
                color=col[name],
                hatch="//" if name in REFERENCE_LABELS else None,
                edgecolor="white",
                linewidth=0.5,
            )
            # a short foot in the bar's colour, so that an accuracy of 0 is seen as 0, not as missing
            ax.plot(
                np.linspace(theta - 0.46 * width, theta + 0.46 * width, 5),
                np.full(5, hole - 0.012),
                color=col[name],
                lw=2.5,
                solid_capstyle="butt",
            )
            top = bar.mean
            if _finite_interval(bar):
                lo, hi = max(bar.low, 0.0), min(bar.high, 1.0)
                ax.plot([theta, theta], [hole + lo, hole + hi], color="black", lw=0.9)
                top = max(top, hi)
            # the value itself, outside the bar and its whisker, read along the radius
            degrees = 90.0 - math.degrees(theta)
            flip = -90.0 < degrees % 360.0 - 180.0 < 90.0  # on the left half: turned to read left to right
            ax.text(
                theta,
                hole + top + 0.03,
                f"{bar.mean:.2f}",
                rotation=degrees + (180.0 if flip else 0.0),
                rotation_mode="anchor",
                ha="right" if flip else "left",
                va="center",
                fontsize=6.5,
                color="0.15",
            )
        ax.text(s * sector + sector / 2, hole + 1.17, scenario, ha="center", va="center", fontsize=10.5)
        ax.plot([s * sector, s * sector], [hole, hole + 1.02], color="0.6", lw=0.8)
    ax.set_ylim(0, hole + 1.25)
    ticks = [0.25, 0.5, 0.75, 1.0]
    ax.set_yticks([hole + t for t in ticks])
    ax.set_yticklabels([])
    for t in ticks:  # on the boundary before the first sector, in the gap between two sectors
        ax.text(
            0.0,
            hole + t,
            f"{t:.0%}",
            ha="center",
            va="center",
            fontsize=8,
            color="0.3",
            bbox={"facecolor": "white", "edgecolor": "none", "pad": 0.6},
        )
    ax.set_xticks([])
    ax.spines["polar"].set_visible(False)
    ax.grid(alpha=0.35)
    ax.set_title(title, fontsize=12, pad=18)
    fig.tight_layout()
    _legend_and_caption(fig, _patches(names, col), caption, ncol=1, legend_right=True)
    return save_figure(fig, stem)


def plot_grouped_bars(panels: list[tuple[str, dict[str, dict[str, Bar]]]], stem, caption: str = "") -> list[Path]:
    """Side-by-side panels of grouped bars: per panel (y label, {scenario: {name: Bar}}), one group
    per scenario, one bar per name, error bars for the 95 % interval."""
    names = _with_references({n for _, v in panels for s in v.values() for n in s})
    col = colors(names)
    fig, axes = plt.subplots(1, len(panels), figsize=(6.4 * len(panels), 4.6), squeeze=False)
    for ax, (ylabel, values) in zip(axes[0], panels):
        scenarios = list(values)
        width = 0.84 / max(len(names), 1)
        for k, name in enumerate(names):
            xs, means, err_lo, err_hi = [], [], [], []
            for s, scenario in enumerate(scenarios):
                bar = values[scenario].get(name)
                if bar is None or not math.isfinite(bar.mean):
                    continue
                xs.append(s - 0.42 + (k + 0.5) * width)
                means.append(bar.mean)
                finite = _finite_interval(bar)
                err_lo.append(bar.mean - bar.low if finite else 0.0)
                err_hi.append(bar.high - bar.mean if finite else 0.0)
            if xs:
                ax.bar(
                    xs,
                    means,
                    width=width * 0.92,
                    color=col[name],
                    hatch="//" if name in REFERENCE_LABELS else None,
                    edgecolor="white",
                    linewidth=0.5,
                    yerr=[err_lo, err_hi],
                    capsize=2.5,
                    error_kw={"elinewidth": 0.9, "ecolor": "black"},
                )
        ax.set_xticks(range(len(scenarios)))
        ax.set_xticklabels(scenarios, rotation=20, ha="right")
        ax.set_ylabel(ylabel)
        ax.grid(axis="y", alpha=0.3)
        ax.set_axisbelow(True)
    fig.tight_layout()
    _legend_and_caption(fig, _patches(names, col), caption, ncol=min(len(names), 5))
    return save_figure(fig, stem)


def plot_tradeoff(
    accuracy: dict[str, dict[str, Bar]],
    collisions: dict[str, dict[str, Bar]],
    stem,
    caption: str = "",
    leave_out: tuple[str, ...] = (),
) -> list[Path]:
    """Accuracy against collisions, one panel per scenario (three to a row): per name a point at
    the two means with both 95 % intervals as whiskers; up and to the left is better on both.
    `leave_out` names are not drawn (the caller says so in the caption)."""
    scenarios = [s for s in accuracy if s in collisions]
    present = {n for s in scenarios for n in accuracy[s] if n in collisions[s] and n not in leave_out}
    names = _with_references(present)
    col = colors(names)
    ncols = min(len(scenarios), 3)
    nrows = math.ceil(len(scenarios) / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.4 * ncols, 3.9 * nrows), squeeze=False)
    for ax, scenario in zip(axes.flat, scenarios):
        for name in names:
            a, c = accuracy[scenario].get(name), collisions[scenario].get(name)
            if a is None or c is None or not (math.isfinite(a.mean) and math.isfinite(c.mean)):
                continue
            ax.errorbar(
                c.mean,
                a.mean,
                xerr=[[c.mean - c.low], [c.high - c.mean]] if _finite_interval(c) else None,
                yerr=[[a.mean - a.low], [a.high - a.mean]] if _finite_interval(a) else None,
                fmt="s" if name in REFERENCE_LABELS else "o",
                color=col[name],
                ms=6,
                elinewidth=1.0,
                capsize=2.5,
                zorder=3 if name == "samarl" else 2,
            )
        ax.set_title(scenario, fontsize=10)
        ax.set_xlabel("collisions (AUV-steps per episode)")
        ax.set_ylabel("tracking accuracy")
        ax.set_xlim(left=0)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(scenarios) :]:
        ax.set_visible(False)
    fig.tight_layout()
    handles = [
        matplotlib.lines.Line2D(
            [], [], color=col[n], marker="s" if n in REFERENCE_LABELS else "o", ls="none", label=label(n)
        )
        for n in names
    ]
    _legend_and_caption(fig, handles, caption, ncol=min(len(handles), 5))
    return save_figure(fig, stem)


# ------------------------------------------------------------------------------ across scenarios


def plot_performance_profiles(
    thresholds: np.ndarray, profiles: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]], stem, caption: str = ""
) -> list[Path]:
    """rliable's performance profile: per algorithm, the share of seeds × scenarios whose
    accuracy is above each threshold (line), with its 95 % interval (band)."""
    names = algorithm_order(set(profiles))
    col = colors(names)
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for name in names:
        point, low, high = profiles[name]
        ax.plot(thresholds, point, color=col[name], lw=1.8, zorder=3 if name == "samarl" else 2)
        if np.isfinite(low).all() and np.isfinite(high).all():
            ax.fill_between(thresholds, low, high, color=col[name], alpha=0.15, lw=0)
    ax.set_xlabel("tracking accuracy τ")
    ax.set_ylabel("share of seeds × scenarios with accuracy > τ")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    handles = [matplotlib.lines.Line2D([], [], color=col[n], lw=2, label=label(n)) for n in names]
    _legend_and_caption(fig, handles, caption, ncol=min(len(handles), 4))
    return save_figure(fig, stem)
