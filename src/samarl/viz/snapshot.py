"""3-D snapshots (matplotlib) of the initial, middle and final phase of an episode."""

from __future__ import annotations

import os

from samarl.extras import require

matplotlib = require("matplotlib", "viz", "drawing 3-D snapshots")
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from samarl.viz.figures import savefig_reproducibly  # noqa: E402
from samarl.viz.scene import SceneData  # noqa: E402

TARGET_COLORS = plt.get_cmap("tab10")


def _draw_world(ax, scene: SceneData) -> None:
    G = scene.terrain_depth.shape[0]
    half = scene.arena_size_m / 2
    xs = np.linspace(-half, half, G)
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    ax.plot_surface(
        X, Y, -scene.terrain_depth, cmap="gist_earth", alpha=0.35, linewidth=0, antialiased=False, rstride=1, cstride=1
    )
    u, v = np.mgrid[0 : 2 * np.pi : 16j, 0 : np.pi : 9j]
    for c, r, cyl in zip(scene.obstacle_center, scene.obstacle_radius, scene.obstacle_is_cylinder):
        if cyl:
            th, z = np.meshgrid(np.linspace(0, 2 * np.pi, 16), np.linspace(-scene.terrain_depth.max(), c[2], 6))
            ax.plot_surface(c[0] + r * np.cos(th), c[1] + r * np.sin(th), z, color="dimgray", alpha=0.4, linewidth=0)
        else:
            ax.plot_surface(
                c[0] + r * np.cos(u) * np.sin(v),
                c[1] + r * np.sin(u) * np.sin(v),
                c[2] + r * np.cos(v),
                color="dimgray",
                alpha=0.4,
                linewidth=0,
            )


def _draw_phase(ax, scene: SceneData, t: int, trail: int) -> None:
    lo = max(0, t - trail)
    for j in range(scene.target_pos.shape[1]):
        col = TARGET_COLORS(j % 10)
        p = scene.target_pos[lo : t + 1, j]
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color=col, lw=1.0, ls="--")
        ax.scatter(*p[-1], color=col, marker="*", s=120, edgecolor="k", depthshade=False)
        ring = np.linspace(0, 2 * np.pi, 40)
        c = scene.target_pos[t, j]
        ax.plot(
            c[0] + scene.d_target_m * np.cos(ring),
            c[1] + scene.d_target_m * np.sin(ring),
            np.full(40, c[2]),
            color=col,
            lw=0.6,
            alpha=0.7,
        )
    for i in range(scene.auv_pos.shape[1]):
        col = TARGET_COLORS(int(scene.assignment[t, i]) % 10)
        p = scene.auv_pos[lo : t + 1, i]
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color=col, lw=1.2)
        marker = "^" if scene.role[i] == 1 else "o"
        face = col if scene.alive[t, i] else "white"
        ax.scatter(*p[-1], color=face, marker=marker, s=40 if scene.role[i] else 22, edgecolor="k", depthshade=False)


def phase_indices(T: int) -> tuple[int, int, int]:
    return 0, (T - 1) // 2, T - 1


def plot_phases(scene: SceneData, path: str, trail: int = 60, zoom: bool = True) -> str:
    """Three panels (initial, middle, final). Writes `path` (PNG or PDF) and returns it."""
    T = scene.auv_pos.shape[0]
    fig = plt.figure(figsize=(16, 5.8))
    for k, (label, t) in enumerate(zip(("initial", "middle", "final"), phase_indices(T))):
        ax = fig.add_subplot(1, 3, k + 1, projection="3d")
        _draw_world(ax, scene)
        _draw_phase(ax, scene, t, trail)
        half = scene.arena_size_m / 2
        if zoom:
            pts = np.concatenate([scene.auv_pos[: t + 1].reshape(-1, 3), scene.target_pos[: t + 1].reshape(-1, 3)])
            lo, hi = pts.min(0) - 40, pts.max(0) + 40
            ax.set_xlim(max(lo[0], -half), min(hi[0], half))
            ax.set_ylim(max(lo[1], -half), min(hi[1], half))
        else:
            ax.set_xlim(-half, half)
            ax.set_ylim(-half, half)
        ax.set_zlim(-scene.terrain_depth.max(), 0)
        ax.set_xlabel("x east [m]")
        ax.set_ylabel("y north [m]")
        ax.set_zlabel("z [m]")
        ax.set_title(f"{label} phase (t = {t} s)")
    if scene.title:
        fig.suptitle(scene.title, fontsize=13)
    fig.text(
        0.01,
        0.01,
        "colour: assigned target; ▲ cluster head, ● follower; ★ target with its desired ring; dashed: target track",
        fontsize=8,
    )
    # leave the top band to the figure title so that it does not sit on the middle panel's title
    fig.tight_layout(rect=(0, 0.03, 1, 0.93 if scene.title else 1))
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    savefig_reproducibly(fig, path, dpi=110)
    plt.close(fig)
    return path
