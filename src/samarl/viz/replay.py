"""Interactive 3-D replay of one episode: a single HTML file that opens offline in any browser.

The static world (seafloor, obstacles) is drawn once; everything that moves (targets with their
desired rings and tracks, AUVs by role with their trails, the beacon links of the step) is a
plotly animation frame, driven by a time slider and play/pause buttons. plotly.js is embedded
in the file, so the replay needs no network and can be attached to a report as is.
"""

from __future__ import annotations

import math
import os

import numpy as np

from samarl.extras import require

require("plotly", "viz", "the interactive 3-D replay")
import plotly.colors  # noqa: E402
import plotly.io as pio  # noqa: E402

from samarl.viz.scene import SceneData  # noqa: E402

MAX_FRAMES = 200  # the default stride keeps the file a few MB and the slider usable
TARGET_COLORS = plotly.colors.qualitative.D3  # the same ten colours as matplotlib's tab10 (snapshot.py)
DEAD_COLOR = "#9a9a9a"
LINK_COLOR = "rgba(40, 40, 40, 0.55)"
RING_VERTICES = 33  # 32 segments, closed
MAX_TERRAIN_GRID = 41  # seafloor vertices per side; a coarser mesh looks the same at arena scale
AUV_KINDS = (  # legend name and marker of each AUV kind; the marker colour is the assigned target's
    ("cluster head (LC-AUV)", {"symbol": "square", "size": 8}),
    ("follower", {"symbol": "circle", "size": 6}),
    ("dead AUV", {"symbol": "x", "size": 6}),
)
LINKS = "beacon links (this step)"
DECIMALS = 1  # 0.1 m is far below what the eye sees in a 600 m arena; short numbers keep the file small


def write_replay(scene: SceneData, path: str, *, stride: int | None = None, trail: int = 60) -> str:
    """Write the replay of `scene` to the HTML file `path` and return the path.

    `stride`: recorded steps per animation frame (default: the smallest that gives at most
    MAX_FRAMES frames); the last step is always a frame. `trail`: how many past steps the trails
    of AUVs and targets show.
    """
    fig = replay_figure(scene, stride=stride, trail=trail)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    # validate=False: the dicts are built from fixed templates here, and plotly's validation of
    # every frame takes longer than building them.
    pio.write_html(
        fig,
        file=path,
        include_plotlyjs=True,
        full_html=True,
        auto_play=False,
        validate=False,
        default_height="96vh",
        config={"displaylogo": False, "responsive": True},
    )
    return path


def replay_figure(scene: SceneData, *, stride: int | None = None, trail: int = 60) -> dict:
    """The replay as a plotly figure dict (data, layout, frames); see `write_replay`."""
    T = scene.auv_pos.shape[0]
    if stride is None:
        stride = default_stride(T)
    if stride < 1:
        raise ValueError(f"stride must be >= 1, got {stride}")
    if trail < 0:
        raise ValueError(f"trail must be >= 0, got {trail}")
    steps = frame_steps(T, stride)
    static = [_seafloor(scene)] + ([_obstacles(scene)] if len(scene.obstacle_radius) else []) + _legend_keys()
    moving = [_moving(scene, t, stride, trail) for t in steps]
    moving_ids = list(range(len(static), len(static) + len(moving[0])))  # frames replace these traces
    frames = [{"name": str(t), "data": data, "traces": moving_ids} for t, data in zip(steps, moving)]
    return {"data": static + moving[0], "layout": _layout(scene, steps), "frames": frames}


def default_stride(T: int) -> int:
    return max(1, math.ceil((T - 1) / (MAX_FRAMES - 1)))


def frame_steps(T: int, stride: int) -> list[int]:
    """Recorded steps shown as frames: every `stride`-th, and the last one."""
    steps = list(range(0, T, stride))
    if steps[-1] != T - 1:
        steps.append(T - 1)
    return steps


# ---------------------------------------------------------------------- static world
def _seafloor(scene: SceneData) -> dict:
    depth = scene.terrain_depth
    every = max(1, math.ceil((depth.shape[0] - 1) / (MAX_TERRAIN_GRID - 1)))
    idx = np.unique(np.r_[np.arange(0, depth.shape[0], every), depth.shape[0] - 1])
    half = scene.arena_size_m / 2
    xs = np.linspace(-half, half, depth.shape[0])[idx]
    z = -depth[np.ix_(idx, idx)]
    return {
        "type": "surface",
        "name": "seafloor",
        "showlegend": True,
        "showscale": False,
        "hoverinfo": "skip",
        # Surface z is indexed [y, x]; the terrain grid is [x, y] (world.terrain).
        "x": _r(xs),
        "y": _r(xs),
        "z": _r(z.T),
        "colorscale": [[0.0, "#5e4b36"], [1.0, "#d8c79f"]],  # deeper is darker
        "lighting": {"ambient": 0.65, "diffuse": 0.6, "specular": 0.05},
    }


def _obstacles(scene: SceneData) -> dict:
    """All obstacles as one mesh: spheres, and cylinders from below the seafloor up to their flat top."""
    floor_z = -float(scene.terrain_depth.max())
    verts: list[np.ndarray] = []
    tris: list[np.ndarray] = []
    for c, r, cyl in zip(scene.obstacle_center, scene.obstacle_radius, scene.obstacle_is_cylinder):
        v, t = _cylinder(c, float(r), floor_z) if cyl else _sphere(c, float(r))
        tris.append(t + sum(len(p) for p in verts))
        verts.append(v)
    v, t = np.concatenate(verts), np.concatenate(tris)
    return {
        "type": "mesh3d",
        "name": "obstacles",
        "showlegend": True,
        "hoverinfo": "skip",
        "x": _r(v[:, 0]),
        "y": _r(v[:, 1]),
        "z": _r(v[:, 2]),
        "i": t[:, 0].tolist(),
        "j": t[:, 1].tolist(),
        "k": t[:, 2].tolist(),
        "color": "#6e6e6e",
        "opacity": 0.6,
        "flatshading": True,
    }


def _sphere(center: np.ndarray, r: float, n_az: int = 16, n_pol: int = 9) -> tuple[np.ndarray, np.ndarray]:
    az, pol = np.meshgrid(np.linspace(0, 2 * np.pi, n_az, endpoint=False), np.linspace(0, np.pi, n_pol), indexing="ij")
    v = center + r * np.stack([np.cos(az) * np.sin(pol), np.sin(az) * np.sin(pol), np.cos(pol)], -1).reshape(-1, 3)
    a = np.arange(n_az)[:, None] * n_pol + np.arange(n_pol - 1)[None, :]  # quad corners [n_az, n_pol-1]
    b = ((np.arange(n_az)[:, None] + 1) % n_az) * n_pol + np.arange(n_pol - 1)[None, :]
    quads = np.stack([a, b, b + 1, a + 1], -1).reshape(-1, 4)
    return v, np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])


def _cylinder(center: np.ndarray, r: float, floor_z: float, n_az: int = 16) -> tuple[np.ndarray, np.ndarray]:
    az = np.linspace(0, 2 * np.pi, n_az, endpoint=False)
    ring = np.stack([center[0] + r * np.cos(az), center[1] + r * np.sin(az)], -1)
    bottom = np.c_[ring, np.full(n_az, floor_z)]
    top = np.c_[ring, np.full(n_az, center[2])]
    v = np.concatenate([bottom, top, [[center[0], center[1], center[2]]]])
    k, k1 = np.arange(n_az), (np.arange(n_az) + 1) % n_az
    side = np.concatenate([np.stack([k, k1, k1 + n_az], -1), np.stack([k, k1 + n_az, k + n_az], -1)])
    cap = np.stack([k + n_az, k1 + n_az, np.full(n_az, 2 * n_az)], -1)
    return v, np.concatenate([side, cap])


# ---------------------------------------------------------------------- moving parts
def _moving(scene: SceneData, t: int, stride: int, trail: int) -> list[dict]:
    """The traces of step t, in a fixed order (frames replace them by position)."""
    past = np.arange(t, max(0, t - trail) - 1, -stride)[::-1]  # trail steps, sampled like the frames
    traces: list[dict] = []
    ring = np.linspace(0, 2 * np.pi, RING_VERTICES)
    for j in range(scene.target_pos.shape[1]):
        col, group, c = _target_color(j), f"target {j + 1}", scene.target_pos[t, j]
        traces.append(
            _points(
                c[None],
                name=group,
                legendgroup=group,
                showlegend=True,
                marker={"symbol": "diamond", "size": 8, "color": col, "line": {"color": "black", "width": 1}},
                text=[group],
            )
        )
        rim = c + scene.d_target_m * np.stack([np.cos(ring), np.sin(ring), np.zeros_like(ring)], -1)
        traces.append(_line(rim, name=f"{group}: desired ring", legendgroup=group, line={"color": col, "width": 2}))
        traces.append(
            _line(
                scene.target_pos[past, j],
                name=f"{group}: track",
                legendgroup=group,
                line={"color": col, "width": 2, "dash": "dash"},
            )
        )
    alive, role, assigned = scene.alive[t], scene.role_at(t), scene.assignment[t]
    color = [_target_color(int(a)) if ok else DEAD_COLOR for a, ok in zip(assigned, alive)]
    for i in range(scene.auv_pos.shape[1]):
        traces.append(
            _line(
                scene.auv_pos[past, i],
                name=f"AUV {i + 1} trail",
                legendgroup="trails",
                line={"color": color[i], "width": 3},
            )
        )
    for (name, marker), sel in zip(AUV_KINDS, (alive & (role == 1), alive & (role != 1), ~alive)):
        ids = np.flatnonzero(sel)
        traces.append(
            _points(
                scene.auv_pos[t, ids],
                name=name,
                legendgroup=name,
                showlegend=False,
                marker={**marker, "color": [color[i] for i in ids], "line": {"color": "black", "width": 1}},
                text=[f"AUV {i + 1} · {name} · target {assigned[i] + 1}" for i in ids],
            )
        )
    traces.append(
        _line(_link_segments(scene, t), name=LINKS, legendgroup=LINKS, line={"color": LINK_COLOR, "width": 1.5})
    )
    return traces


def _legend_keys() -> list[dict]:
    """Empty traces that only carry the legend entries of the AUVs, their trails and the links.

    The real traces change colour with the assignment and may be empty in a frame (no dead AUV,
    no beacon yet), so their own legend entry would flicker or vanish; a key in the same
    legendgroup stays, and clicking it still hides the whole group.
    """
    nothing = {"x": [None], "y": [None], "z": [None], "type": "scatter3d", "hoverinfo": "skip", "showlegend": True}
    keys = [
        {
            **nothing,
            "mode": "markers",
            "name": name,
            "legendgroup": name,
            "marker": {
                **marker,
                "color": DEAD_COLOR if name == "dead AUV" else "white",
                "line": {"color": "black", "width": 1},
            },
        }
        for name, marker in AUV_KINDS
    ]
    keys.append(
        {
            **nothing,
            "mode": "lines",
            "name": "AUV trails (colour: assigned target)",
            "legendgroup": "trails",
            "line": {"color": "#555555", "width": 3},
        }
    )
    keys.append(
        {**nothing, "mode": "lines", "name": LINKS, "legendgroup": LINKS, "line": {"color": LINK_COLOR, "width": 1.5}}
    )
    return keys


def _link_segments(scene: SceneData, t: int) -> np.ndarray:
    """Segments between live AUVs where a beacon was received either way this step, NaN-separated [3L, 3]."""
    heard = scene.topology[t] | scene.topology[t].T
    live = scene.alive[t]
    i, j = np.nonzero(np.triu(heard & live[:, None] & live[None, :], k=1))
    p = scene.auv_pos[t]
    gap = np.full((len(i), 3), np.nan)
    return np.stack([p[i], p[j], gap], 1).reshape(-1, 3)


def _points(p: np.ndarray, **kw) -> dict:
    return {"type": "scatter3d", "mode": "markers", "hoverinfo": "text", **_xyz(p), **kw}


def _line(p: np.ndarray, **kw) -> dict:
    """A line without its own legend entry (a target's entry or a legend key names it)."""
    return {"type": "scatter3d", "mode": "lines", "hoverinfo": "skip", "showlegend": False, **_xyz(p), **kw}


def _xyz(p: np.ndarray) -> dict:
    p = np.asarray(p, dtype=np.float64).reshape(-1, 3)
    return {"x": _r(p[:, 0]), "y": _r(p[:, 1]), "z": _r(p[:, 2])}


def _r(a: np.ndarray) -> list:
    """Rounded nested lists; NaN becomes None, which plotly draws as a gap in a line."""
    a = np.round(np.asarray(a, dtype=np.float64), DECIMALS)  # float64 first: float32 prints 12.300000190734863
    return np.where(np.isnan(a), None, a).tolist()


def _target_color(j: int) -> str:
    return TARGET_COLORS[j % len(TARGET_COLORS)]


# ---------------------------------------------------------------------- layout and controls
def _layout(scene: SceneData, steps: list[int]) -> dict:
    half = scene.arena_size_m / 2
    depth = float(scene.terrain_depth.max())
    water = {"showbackground": True, "backgroundcolor": "#e9f1f7", "gridcolor": "white"}
    frame_now = {"mode": "immediate", "frame": {"duration": 0, "redraw": True}, "transition": {"duration": 0}}
    return {
        "title": {"text": scene.title or "episode replay", "x": 0.02},
        "margin": {"l": 0, "r": 0, "t": 40, "b": 0},
        "legend": {"x": 0.01, "y": 0.97, "bgcolor": "rgba(255,255,255,0.8)", "groupclick": "togglegroup"},
        "scene": {
            "domain": {"x": [0.2, 1.0], "y": [0.1, 1.0]},  # the legend on the left, the slider below
            "xaxis": {"title": {"text": "x east [m]"}, "range": [-half, half], **water},
            "yaxis": {"title": {"text": "y north [m]"}, "range": [-half, half], **water},
            "zaxis": {"title": {"text": "z [m] (surface 0)"}, "range": [-depth - 5, 0], "dtick": 40, **water},
            # The arena is about four times wider than deep: at true aspect every depth change
            # would look flat, so z is stretched about 1.5 times.
            "aspectmode": "manual",
            "aspectratio": {"x": 1, "y": 1, "z": 0.4},
            "camera": {"eye": {"x": 0.9, "y": -1.15, "z": 0.55}, "center": {"x": 0, "y": 0, "z": -0.1}},
        },
        "updatemenus": [
            {
                "type": "buttons",
                "direction": "left",
                "x": 0.02,
                "y": 0.02,
                "xanchor": "left",
                "yanchor": "bottom",
                "pad": {"r": 10, "t": 10},
                "buttons": [
                    {
                        "label": "▶ play",
                        "method": "animate",
                        "args": [None, {**frame_now, "frame": {"duration": 80, "redraw": True}, "fromcurrent": True}],
                    },
                    {"label": "❚❚ pause", "method": "animate", "args": [[None], frame_now]},
                ],
            }
        ],
        "sliders": [
            {
                "x": 0.2,
                "y": 0.02,
                "len": 0.78,
                "xanchor": "left",
                "yanchor": "bottom",
                "pad": {"t": 10},
                "currentvalue": {"prefix": "t = ", "suffix": " s", "font": {"color": "#333"}},
                "font": {"color": "rgba(0,0,0,0)"},  # up to MAX_FRAMES tick labels would overprint each other
                "steps": [
                    {"label": f"{t * scene.dt_s:g}", "method": "animate", "args": [[str(t)], frame_now]} for t in steps
                ],
            }
        ],
    }
