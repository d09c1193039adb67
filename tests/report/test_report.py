"""`samarl report DIR` on a tiny real sweep: every figure, the tables against the run files, and
clear errors for directories that are not sweeps."""

import json
import shutil

import matplotlib
import numpy as np
import pytest

from samarl.experiments import report as rep
from samarl.experiments.stats import interval, mean_ci

from report_sweep import ALGORITHMS, PRESETS, SEEDS

FIGURES = ("convergence", "accuracy_polar", "accuracy_collisions", "communication", "snapshot_4v2")


def _table(md: str, heading: str) -> list[dict[str, str]]:
    """The rows of the first markdown table after `## heading`, as {column: cell}."""
    section = md.split(f"## {heading}\n", 1)[1]
    lines = [line for line in section.split("\n## ")[0].splitlines() if line.startswith("|")]
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    return [dict(zip(header, (c.strip() for c in line.strip("|").split("|")))) for line in lines[2:]]


def _eval_final(sweep_dir, algo, preset, seed) -> dict:
    return json.loads((sweep_dir / algo / preset / f"seed{seed}" / "eval_final.json").read_text())


def _seed_mean(sweep_dir, algo, preset, metric) -> float:
    """What the report must show: the mean over seeds of each seed's mean over its episodes."""
    return float(np.mean([np.mean(_eval_final(sweep_dir, algo, preset, s)["metrics"][metric]) for s in SEEDS]))


@pytest.mark.parametrize("name", FIGURES)
def test_report_writes_each_figure_as_png_and_pdf(report_dir, name):
    png, pdf = report_dir / f"{name}.png", report_dir / f"{name}.pdf"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    assert pdf.read_bytes()[:5] == b"%PDF-" and pdf.stat().st_size > 5_000
    assert f"]({name}.png)" in (report_dir / "results.md").read_text()


def test_no_temporary_files_are_left(report_dir):
    assert not [p.name for p in report_dir.iterdir() if ".tmp" in p.name]


def test_convergence_figure_has_the_six_scenario_panels(sweep_dir, monkeypatch, tmp_path):
    from samarl.viz import figures

    seen = {}
    original = figures.save_figure

    def save_and_keep_axes(fig, stem):
        seen["axes"] = list(fig.axes)
        return original(fig, stem)

    monkeypatch.setattr(figures, "save_figure", save_and_keep_axes)
    sweep = rep.load_sweep(sweep_dir, skip=sweep_dir / "report")
    rows = [[f"{s}-{c}" for s in rep.PAPER_SCALES] for c in rep.CONDITIONS]
    panels = rep.convergence_panels(sweep, rows)
    figures.plot_convergence(panels, tmp_path / "convergence", rep.CONVERGENCE_CAPTION)
    assert len(seen["axes"]) == 6
    by_title = {ax.get_title(): ax for ax in seen["axes"]}
    # the presets of the sweep have a line per algorithm; the others are drawn empty with a note
    assert len(by_title["4 AUVs tracking 2 targets"].get_lines()) == len(ALGORITHMS)
    assert len(by_title["4 AUVs tracking 2 targets (interfered)"].get_lines()) == len(ALGORITHMS)
    empty = by_title["12 AUVs tracking 4 targets"]
    assert not empty.get_lines() and "no runs" in " ".join(t.get_text() for t in empty.texts)
    matplotlib.pyplot.close("all")


def test_accuracy_table_has_a_row_per_algorithm_and_preset_with_the_mean_over_seeds(sweep_dir, report_dir):
    rows = {
        (r["scenario"], r["policy"]): r for r in _table((report_dir / "results.md").read_text(), "Tracking accuracy")
    }
    for algo in ALGORITHMS:
        for preset in PRESETS:
            row = rows[(preset, algo.upper())]
            assert row["tracking accuracy"] == f"{_seed_mean(sweep_dir, algo, preset, 'accuracy'):.3f}"
            assert row["n"] == str(len(SEEDS)) and row["interval over"] == "seeds"
    assert rows[("4v2-calm", "scripted (reference)")]["interval over"] == "episodes"
    assert ("4v2-calm", "random (reference)") in rows


def test_other_metrics_table_holds_the_mean_over_seeds_of_each_metric(sweep_dir, report_dir):
    rows = {(r["scenario"], r["policy"]): r for r in _table((report_dir / "results.md").read_text(), "Other metrics")}
    for algo in ALGORITHMS:
        for preset in PRESETS:
            for metric, column, decimals in rep.METRICS[1:]:
                cell = rows[(preset, algo.upper())][column]
                assert cell.split(" ")[0] == f"{_seed_mean(sweep_dir, algo, preset, metric):.{decimals}f}", (
                    algo,
                    preset,
                    metric,
                )


def test_the_return_terms_are_weighted_seed_means_that_add_up_to_the_return(sweep_dir, report_dir):
    from samarl.experiments.report_markdown import RETURN_TERMS

    rows = {
        (r["scenario"], r["policy"]): r for r in _table((report_dir / "results.md").read_text(), "The return's terms")
    }
    for algo in ALGORITHMS:
        for preset in PRESETS:
            row = rows[(preset, algo.upper())]
            weights = json.loads((sweep_dir / algo / preset / "seed0" / "scenario.json").read_text())["reward"]
            terms = {t: float(row[f"{t} (weighted)"].split(" ")[0]) for t in RETURN_TERMS}
            for t in RETURN_TERMS:
                expected = weights[f"w_{t}"] * _seed_mean(sweep_dir, algo, preset, f"reward_{t}")
                assert terms[t] == pytest.approx(expected, abs=0.006), (algo, preset, t)
            # six terms rounded to two decimals: their sum is within 0.03 of the return
            assert sum(terms.values()) == pytest.approx(float(row["evaluation return"].split(" ")[0]), abs=0.03)
    assert ("4v2-calm", "scripted (reference)") in rows


def test_results_json_holds_the_seed_means_and_their_bounded_interval(sweep_dir, report_dir):
    results = json.loads((report_dir / "results.json").read_text())["scenarios"]
    for algo in ALGORITHMS:
        for preset in PRESETS:
            for metric in ("distance_error_m", "bits_per_auv_s", "return"):
                per_seed = [float(np.mean(_eval_final(sweep_dir, algo, preset, s)["metrics"][metric])) for s in SEEDS]
                entry = results[preset][algo][metric]
                expected = interval(per_seed, metric)
                assert entry["values"] == pytest.approx(per_seed)
                assert (entry["mean"], entry["low"], entry["high"]) == pytest.approx(
                    (expected.mean, expected.low, expected.high)
                )


def test_setup_table_reads_the_budget_from_the_run_files(sweep_dir, report_dir):
    rows = _table((report_dir / "results.md").read_text(), "Setup")
    assert {(r["scenario"], r["algorithm"]) for r in rows} == {(p, a.upper()) for p in PRESETS for a in ALGORITHMS}
    for r in rows:
        meta = json.loads((sweep_dir / r["algorithm"].lower() / r["scenario"] / "seed0" / "run.json").read_text())
        assert r["env-step budget"] == f"{meta['trainer']['total_env_steps']:,}"
        assert r["complete seeds"] == f"{len(SEEDS)} of {len(SEEDS)}"
        episodes = len(
            (sweep_dir / r["algorithm"].lower() / r["scenario"] / "seed0" / "episodes.jsonl").read_text().splitlines()
        )
        assert r["training episodes"] == str(episodes)


def test_incomplete_runs_missing_trajectories_and_wall_time_are_read_from_the_files(sweep_dir, tmp_path):
    copy = tmp_path / "sweep"
    shutil.copytree(sweep_dir, copy, ignore=shutil.ignore_patterns("report", "tb", "checkpoint.pt", "trajectories.npz"))
    (copy / "mappo" / "4v2-calm" / "seed1" / "eval_final.json").unlink()
    (copy / "sweep.json").write_text(
        json.dumps(
            {
                "grid": {},
                "runs": [
                    {"path": "maddpg/4v2-calm/seed0", "seconds": 120.0},
                    {"path": "maddpg/4v2-calm/seed1", "seconds": 180.0},
                ],
            }
        )
    )
    # The training's own clock (eval.jsonl's wall_s) first; sweep.json's seconds where a run has none.
    clocks = {("maddpg", "4v2-calm"): (None, None), ("mappo", "4v2-calm"): (600.0, 900.0)}
    clocks[("mappo", "4v2-interfered")] = (None, None)
    for (algo, preset), seconds in clocks.items():
        for seed, clock in zip(SEEDS, seconds):
            log = copy / algo / preset / f"seed{seed}" / "eval.jsonl"
            records = [json.loads(line) for line in log.read_text().splitlines()]
            for r in records:
                r.pop("wall_s", None)
            if clock is not None:
                records[-1]["wall_s"] = clock
            log.write_text("".join(json.dumps(r) + "\n" for r in records))
    written = rep.write_report(copy, tmp_path / "out")
    md = (tmp_path / "out" / "results.md").read_text()
    assert "`mappo/4v2-calm/seed1`" in md.split("## Figures")[0]
    setup = {(r["scenario"], r["algorithm"]): r for r in _table(md, "Setup")}
    assert setup[("4v2-calm", "MAPPO")]["complete seeds"] == "1 of 2"
    assert setup[("4v2-calm", "MADDPG")]["wall time per seed"] == "2.0–3.0 min"
    assert setup[("4v2-calm", "MAPPO")]["wall time per seed"] == "10.0–15.0 min"
    assert setup[("4v2-interfered", "MAPPO")]["wall time per seed"] == "not recorded"
    accuracy = {(r["scenario"], r["policy"]): r for r in _table(md, "Tracking accuracy")}
    assert accuracy[("4v2-calm", "MAPPO")]["n"] == "1" and accuracy[("4v2-calm", "MAPPO")]["95 % interval"] == "—"
    assert "- 4v2: skipped, no run of this scale has trajectories.npz." in md
    assert "snapshot_4v2" not in written


def test_an_empty_directory_is_an_error_naming_the_layout(tmp_path):
    with pytest.raises(rep.ReportError, match="no training runs found; expected DIR/ALGO/PRESET/seedS/"):
        rep.write_report(tmp_path)


def test_a_missing_directory_is_an_error(tmp_path):
    with pytest.raises(rep.ReportError, match="not a directory"):
        rep.write_report(tmp_path / "absent")


def _one_run_copy(sweep_dir, tmp_path):
    run = tmp_path / "sweep" / "maddpg" / "4v2-calm" / "seed0"
    shutil.copytree(
        sweep_dir / "maddpg" / "4v2-calm" / "seed0", run, ignore=shutil.ignore_patterns("tb", "checkpoint.pt")
    )
    return tmp_path / "sweep", run


def test_a_run_json_that_is_not_json_is_an_error_naming_the_file(sweep_dir, tmp_path):
    root, run = _one_run_copy(sweep_dir, tmp_path)
    (run / "run.json").write_text("{not json")
    with pytest.raises(rep.ReportError, match=r"seed0/run.json: not valid JSON"):
        rep.write_report(root)


def test_a_seed_folder_without_run_json_is_an_error(sweep_dir, tmp_path):
    root, run = _one_run_copy(sweep_dir, tmp_path)
    (run / "run.json").unlink()
    with pytest.raises(rep.ReportError, match=r"seed0/run.json: missing"):
        rep.write_report(root)


def test_an_eval_final_without_metrics_is_an_error_naming_the_format(sweep_dir, tmp_path):
    root, run = _one_run_copy(sweep_dir, tmp_path)
    (run / "eval_final.json").write_text(json.dumps({"episodes": 2, "seed": 0}))
    with pytest.raises(rep.ReportError, match=r"eval_final.json: expected .*metrics"):
        rep.write_report(root)


def test_a_bad_episode_line_is_an_error_naming_the_line(sweep_dir, tmp_path):
    root, run = _one_run_copy(sweep_dir, tmp_path)
    lines = (run / "episodes.jsonl").read_text().splitlines()
    (run / "episodes.jsonl").write_text("\n".join([lines[0], '{"episode": 2}'] + lines[2:]) + "\n")
    with pytest.raises(rep.ReportError, match=r"episodes.jsonl is damaged: line 2 .*'return'"):
        rep.write_report(root)


def test_a_run_in_the_wrong_folder_is_an_error(sweep_dir, tmp_path):
    root, run = _one_run_copy(sweep_dir, tmp_path)
    shutil.move(str(root / "maddpg"), str(root / "mappo"))
    with pytest.raises(rep.ReportError, match="algorithm 'maddpg' does not match its folder 'mappo'"):
        rep.write_report(root)


def test_the_cli_reports_a_bad_directory_with_exit_status_2(tmp_path, capsys):
    from samarl.cli import main

    assert main(["report", str(tmp_path)]) == 2
    assert "no training runs found" in capsys.readouterr().err


# ---------------------------------------------------------------------------- convergence curves


def test_bins_average_consecutive_episodes_and_drop_the_partial_last_bin():
    assert rep.binned(np.arange(7.0), 3).tolist() == [1.0, 4.0]


def test_smoothing_is_a_centred_moving_average_that_shrinks_at_the_ends():
    y = np.array([0.0, 10.0, 20.0, 30.0, 40.0, 50.0])
    assert rep.smoothed(y, 5).tolist() == pytest.approx([10.0, 15.0, 20.0, 30.0, 35.0, 40.0])


def test_the_curve_ends_where_fewer_than_two_seeds_remain():
    long, mid, short = np.ones(50), np.ones(30), np.ones(10)
    curve = rep.convergence_curve([long, mid, short], width=5)
    assert len(curve.x) == 6 and curve.seeds == 3  # the second-longest seed has 6 bins
    assert curve.x[0] == 2.5 and curve.x[-1] == 27.5


def test_the_band_is_the_bootstrap_interval_over_seeds_per_bin():
    """Over seeds, not their raw spread, and never wider than it: the t-interval of three seeds
    (t = 4.3) reaches far past them."""
    a, b, c = np.zeros(4), np.full(4, 2.0), np.full(4, 7.0)
    curve = rep.convergence_curve([a, b, c], width=1)
    expected = interval([0.0, 2.0, 7.0], "return")
    assert curve.mean == pytest.approx(np.full(4, expected.mean))
    assert (curve.low[0], curve.high[0]) == pytest.approx((expected.low, expected.high))
    assert 0.0 <= curve.low[0] < curve.high[0] <= 7.0 and mean_ci([0.0, 2.0, 7.0]).low < 0.0


def test_a_single_seed_gives_its_own_line_without_a_band():
    curve = rep.convergence_curve([np.arange(10.0)], width=2)
    assert curve.seeds == 1 and (curve.low == curve.mean).all() and (curve.high == curve.mean).all()


def test_the_grid_has_about_a_hundred_bins():
    assert rep.bin_width(80) == 1 and rep.bin_width(1000) == 10 and rep.bin_width(1001) == 11


def test_the_calm_to_interfered_change_is_the_difference_of_the_seed_means(sweep_dir, report_dir):
    rows = _table((report_dir / "results.md").read_text(), "Calm and interfered")
    assert {(r["scale"], r["algorithm"]) for r in rows} == {("4v2", a.upper()) for a in ALGORITHMS}
    for r in rows:
        calm, interfered = (_seed_mean(sweep_dir, r["algorithm"].lower(), p, "accuracy") for p in PRESETS)
        assert float(r["change"].split()[0]) == pytest.approx(interfered - calm, abs=1e-3)
        assert r["seeds (calm, interfered)"] == f"{len(SEEDS)}, {len(SEEDS)}"
