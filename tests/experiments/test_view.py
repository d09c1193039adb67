"""`samarl view`: the 3-D replay of one evaluated episode of a run."""

import json
import re

import numpy as np

from samarl.cli import main


def frames_in_html(html: str) -> list[dict]:
    """The frames as the browser receives them (the argument of Plotly.addFrames)."""
    found = re.search(r"Plotly\.addFrames\('[^']+', (\[.*\])\);", html, flags=re.DOTALL)
    assert found, "no Plotly.addFrames call in the file"
    return json.loads(found.group(1))


def auv_x(frame: dict) -> list[float]:
    return sorted(x for d in frame["data"] if d["name"] in ("cluster head (LC-AUV)", "follower") for x in d["x"])


def test_view_writes_the_replay_of_the_chosen_episode(trained_run, tmp_path, capsys):
    out = tmp_path / "ep1.html"
    assert main(["view", str(trained_run), "--episode", "1", "--out", str(out)]) == 0
    assert str(out) in capsys.readouterr().out
    html = out.read_text()
    assert "mappo on 4v2-calm, episode 1 (seed 2000000)" in html
    frames = frames_in_html(html)
    assert len(frames) == 21  # the reset and 20 steps, every one a frame
    # The first frame shows the recorded launch of episode 1, not that of episode 0.
    launch = np.load(trained_run / "trajectories.npz")["auv_pos"][0]  # [episodes, N, 3]
    assert auv_x(frames[0]) == sorted(np.round(launch[1, :, 0].astype(float), 1).tolist())
    assert auv_x(frames[0]) != sorted(np.round(launch[0, :, 0].astype(float), 1).tolist())


def test_view_of_a_run_without_trajectories_evaluates_it_first(trained_run, capsys):
    (trained_run / "trajectories.npz").unlink()
    before = json.loads((trained_run / "eval_final.json").read_text())
    assert main(["view", str(trained_run)]) == 0
    assert (trained_run / "replay_episode0.html").exists()
    after = json.loads((trained_run / "eval_final.json").read_text())
    assert (after["episodes"], after["seed"], after["metrics"]) == (
        before["episodes"],
        before["seed"],
        before["metrics"],
    )
    assert (trained_run / "trajectories.npz").exists()


def test_view_of_an_episode_that_was_not_evaluated_fails_clearly(trained_run, capsys):
    assert main(["view", str(trained_run), "--episode", "2"]) == 2
    assert "episode 2 is not one of the 2 evaluated episodes (0 to 1)" in capsys.readouterr().err


def test_view_refuses_trajectories_of_other_worlds(trained_run, capsys):
    record = json.loads((trained_run / "eval_final.json").read_text())
    record["seed"] = 5
    (trained_run / "eval_final.json").write_text(json.dumps(record))
    assert main(["view", str(trained_run)]) == 2
    assert "does not start in the worlds of seed 5" in capsys.readouterr().err


def test_view_of_a_folder_that_does_not_exist_says_so(tmp_path, capsys):
    assert main(["view", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err
    assert f"{tmp_path / 'missing'} does not exist" in err and err.count("\n") == 1
