"""The replay file: self-contained, one frame per shown step, and what each frame draws."""

import json
import re

import numpy as np
import plotly.graph_objects as go
import pytest

from samarl.viz.replay import DEAD_COLOR, LINKS, MAX_FRAMES, default_stride, frame_steps, replay_figure, write_replay
from samarl.viz.scene import SceneData


def _scene(T: int = 21, N: int = 4, M: int = 2) -> SceneData:
    """A hand-made world: flat seafloor, one sphere and one cylinder, targets moving east, AUVs
    circling them, every beacon heard."""
    t = np.arange(T, dtype=np.float64)[:, None]
    target = np.stack(
        [np.broadcast_to(-100 + 5 * t, (T, M)), np.broadcast_to(60.0 * np.arange(M), (T, M)), np.full((T, M), -40.0)],
        -1,
    )
    assignment = np.tile(np.arange(N) % M, (T, 1))
    angle = 0.1 * t + 2 * np.pi * np.arange(N) / N
    auv = target[:, assignment[0]] + 30 * np.stack([np.cos(angle), np.sin(angle), np.zeros_like(angle)], -1)
    return SceneData(
        arena_size_m=600.0,
        terrain_depth=np.full((9, 9), 140.0),
        obstacle_center=np.array([[0.0, -150.0, -60.0], [150.0, 150.0, -50.0]]),
        obstacle_radius=np.array([20.0, 25.0]),
        obstacle_is_cylinder=np.array([False, True]),
        auv_pos=auv,
        target_pos=target,
        assignment=assignment,
        alive=np.ones((T, N), dtype=bool),
        ring_points=auv.copy(),
        topology=np.ones((T, N, N), dtype=bool),
        role=np.array([1] + [0] * (N - 1)),
        d_target_m=30.0,
    )


def _frames_in_html(html: str) -> list[dict]:
    """The frames as the browser receives them (the argument of Plotly.addFrames)."""
    found = re.search(r"Plotly\.addFrames\('[^']+', (\[.*\])\);", html, flags=re.DOTALL)
    assert found, "no Plotly.addFrames call in the file"
    return json.loads(found.group(1))


def _trace(frame: dict, name: str) -> dict:
    (trace,) = [d for d in frame["data"] if d["name"] == name]
    return trace


def test_html_embeds_plotly_and_loads_nothing_from_the_network(tmp_path, episode_scene):
    html = open(write_replay(episode_scene, str(tmp_path / "replay.html"))).read()
    assert "plotly.js v" in html  # the bundle's own banner: the library is inside the file
    assert not re.search(r"<script[^>]*\bsrc=", html), "a script is loaded from elsewhere"
    assert not re.search(r"<link[^>]*\bhref=", html), "a stylesheet is loaded from elsewhere"


def test_html_holds_one_frame_per_shown_step(tmp_path):
    html = open(write_replay(_scene(T=31), str(tmp_path / "replay.html"), stride=4)).read()
    frames = _frames_in_html(html)
    assert [f["name"] for f in frames] == ["0", "4", "8", "12", "16", "20", "24", "28", "30"]


def test_default_stride_keeps_at_most_max_frames_and_the_last_step():
    for T in (1, 2, MAX_FRAMES - 1, MAX_FRAMES, MAX_FRAMES + 1, 401, 1001, 5000):
        steps = frame_steps(T, default_stride(T))
        assert len(steps) <= MAX_FRAMES, T
        assert steps[0] == 0 and steps[-1] == T - 1, T
    assert default_stride(MAX_FRAMES) == 1  # a short episode shows every step


def test_figure_is_valid_plotly():
    # write_replay skips plotly's validation for speed; a misspelt property would fail here.
    go.Figure(replay_figure(_scene(), stride=5))


def test_world_without_obstacles_has_no_obstacle_mesh():
    scene = _scene()
    scene.obstacle_center, scene.obstacle_radius = np.zeros((0, 3)), np.zeros(0)
    scene.obstacle_is_cylinder = np.zeros(0, dtype=bool)
    fig = replay_figure(scene)
    go.Figure(fig)
    assert "obstacles" not in [d["name"] for d in fig["data"]]


def test_real_episode_figure_is_valid_plotly(episode_scene):
    go.Figure(replay_figure(episode_scene))


def test_trail_shows_the_last_trail_steps_sampled_like_the_frames():
    scene = _scene(T=41)
    fig = replay_figure(scene, stride=2, trail=10)
    frame = next(f for f in fig["frames"] if f["name"] == "20")
    trail = _trace(frame, "AUV 1 trail")
    assert trail["x"] == pytest.approx(np.round(scene.auv_pos[10:21:2, 0, 0], 1).tolist())


def test_beacon_links_join_only_live_auvs():
    scene = _scene(N=4)
    scene.alive[5:, 3] = False
    fig = replay_figure(scene, stride=1)
    ends = lambda frame: sum(x is not None for x in _trace(frame, LINKS)["x"])  # noqa: E731
    assert ends(fig["frames"][0]) == 2 * 6  # 4 live AUVs, every pair heard: 6 links
    assert ends(fig["frames"][5]) == 2 * 3  # AUV 4 dead: the 3 links among the others


def test_no_link_where_no_beacon_was_heard():
    scene = _scene(N=3)
    scene.topology[:] = np.eye(3, dtype=bool)  # each node only "hears" itself
    scene.topology[:, 0, 1] = True  # AUV 1 heard AUV 2
    fig = replay_figure(scene, stride=1)
    xs = _trace(fig["frames"][0], LINKS)["x"]
    assert xs == pytest.approx(np.round([scene.auv_pos[0, 0, 0], scene.auv_pos[0, 1, 0]], 1).tolist() + [None])


def test_dead_auv_is_drawn_grey_among_the_dead():
    scene = _scene(N=4)
    scene.alive[10:, 2] = False
    frame = replay_figure(scene, stride=1)["frames"][10]
    dead = _trace(frame, "dead AUV")
    assert dead["marker"]["color"] == [DEAD_COLOR]
    assert dead["x"] == pytest.approx([round(float(scene.auv_pos[10, 2, 0]), 1)])
    assert len(_trace(frame, "follower")["x"]) == 2  # AUVs 2 and 4; AUV 1 heads the cluster


def test_auvs_take_the_colour_of_their_assigned_target():
    scene = _scene(N=4, M=2)
    frame = replay_figure(scene, stride=1)["frames"][0]
    target_colors = [_trace(frame, f"target {j + 1}")["marker"]["color"] for j in range(2)]
    followers = _trace(frame, "follower")  # AUVs 2, 3, 4 assigned to targets 2, 1, 2
    assert followers["marker"]["color"] == [target_colors[1], target_colors[0], target_colors[1]]


def test_recorded_roles_move_the_head_marker():
    scene = _scene(T=21, N=4)
    scene.roles = np.tile(scene.role, (21, 1))
    scene.roles[12:] = [0, 0, 1, 0]  # AUV 3 is elected head at step 12
    frames = replay_figure(scene, stride=1)["frames"]
    head = lambda t: _trace(frames[t], "cluster head (LC-AUV)")["x"]  # noqa: E731
    assert head(11) == pytest.approx([round(float(scene.auv_pos[11, 0, 0]), 1)])
    assert head(12) == pytest.approx([round(float(scene.auv_pos[12, 2, 0]), 1)])


def test_desired_ring_surrounds_its_target_at_d_target():
    scene = _scene()
    frame = replay_figure(scene, stride=1)["frames"][7]
    ring = _trace(frame, "target 2: desired ring")
    offset = np.array([ring["x"], ring["y"]]).T - scene.target_pos[7, 1, :2]
    assert np.hypot(*offset.T) == pytest.approx(scene.d_target_m, abs=0.1)
    assert set(ring["z"]) == {round(float(scene.target_pos[7, 1, 2]), 1)}


def test_bad_stride_is_refused():
    with pytest.raises(ValueError, match="stride"):
        replay_figure(_scene(), stride=0)


def test_scene_from_episode_keeps_recorded_roles(episode):
    from samarl.viz.scene import scene_from_episode

    env, traj = episode
    without = {k: v for k, v in traj.items() if k != "roles"}
    assert scene_from_episode(env, without).roles is None  # the launch role throughout
    T, _, N = traj["alive"].shape
    roles = np.zeros((T, 1, N), dtype=np.int64)
    roles[:, 0, 1] = 1
    scene = scene_from_episode(env, {**traj, "roles": roles})
    assert scene.role_at(T - 1).tolist() == [0, 1] + [0] * (N - 2)
