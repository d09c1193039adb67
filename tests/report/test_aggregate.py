"""The across-scenarios section of the report: which runs take part, and that its numbers are
rliable's definitions (samarl.experiments.stats) of the per-seed accuracies."""

import json
from pathlib import Path

import numpy as np
import pytest

from samarl.experiments import aggregate
from samarl.experiments import report as rep
from samarl.experiments.report_cells import seed_shortfalls
from samarl.experiments.stats import iqm, probability_of_improvement
from samarl.experiments.sweep_reader import Run, Sweep


def _run(algo: str, preset: str, seed: int, accuracy: list[float] | None) -> Run:
    final = None if accuracy is None else {"episodes": len(accuracy), "metrics": {"accuracy": accuracy}}
    return Run(algo, preset, seed, Path(f"/{algo}/{preset}/seed{seed}"), {}, {}, np.zeros(0), final)


def _sweep() -> Sweep:
    rng = np.random.default_rng(0)
    runs = []
    for preset in ("4v2-calm", "12v4-calm"):
        for seed in range(3):
            runs.append(_run("samarl", preset, seed, list(rng.uniform(0.7, 1.0, 4))))
        for seed in range(2):
            runs.append(_run("mappo", preset, seed, list(rng.uniform(0.3, 0.9, 4))))
    runs.append(_run("mappo", "4v2-calm", 2, None))  # not complete: left out
    runs.append(_run("samarl", "6v3-calm", 0, [0.5] * 4))  # a scenario MAPPO lacks: left out
    return Sweep(Path("/sweep"), runs, [])


def _matrix(sweep: Sweep, algo: str, seeds) -> np.ndarray:
    presets = ["4v2-calm", "12v4-calm"]
    by = {
        (r.preset, r.seed): float(np.mean(r.final["metrics"]["accuracy"]))
        for r in sweep.runs
        if r.algorithm == algo and r.final
    }
    return np.array([[by[(p, s)] for p in presets] for s in seeds])


def test_the_aggregate_is_over_sa_marls_scenarios_and_a_baseline_short_of_them_is_compared_apart():
    sweep = _sweep()
    agg = aggregate.across_scenarios(sweep)
    # SA-MARL has finished 6v3-calm too (seed 0 only), MAPPO has not: MAPPO is compared apart
    assert agg.scenarios == ["4v2-calm", "6v3-calm", "12v4-calm"]
    assert agg.seeds == {"samarl": [0]} and set(agg.partial) == {"mappo"}
    pair = agg.partial["mappo"]
    assert pair.scenarios == ["4v2-calm", "12v4-calm"]
    assert pair.seeds == {"samarl": [0, 1, 2], "mappo": [0, 1]}
    x, y = _matrix(sweep, "samarl", [0, 1, 2]), _matrix(sweep, "mappo", [0, 1])
    assert pair.iqm["samarl"][0] == pytest.approx(iqm(x))
    assert pair.mean["mappo"][0] == pytest.approx(y.mean())
    point, low, high = pair.improvement["mappo"]
    assert point == pytest.approx(probability_of_improvement(x, y)) and 0.0 <= low <= point <= high <= 1.0
    assert "samarl" not in pair.improvement and not pair.partial
    profile = agg.profiles["samarl"][0]
    assert profile[0] == 1.0 and (np.diff(profile) <= 0).all()


def test_every_algorithm_on_sa_marls_scenarios_shares_one_table_and_without_sa_marl_the_common_ones_count():
    sweep = _sweep()
    full = Sweep(sweep.root, [r for r in sweep.runs if r.preset != "6v3-calm"], [])
    agg = aggregate.across_scenarios(full)
    assert agg.scenarios == ["4v2-calm", "12v4-calm"] and not agg.partial
    assert agg.seeds == {"samarl": [0, 1, 2], "mappo": [0, 1]}
    assert agg.improvement["mappo"] == pytest.approx(
        aggregate.across_scenarios(sweep).partial["mappo"].improvement["mappo"]
    )
    lines = aggregate.markdown(agg, str)
    assert not any("not finished every one" in line for line in lines)
    assert any("not finished every one" in line for line in aggregate.markdown(aggregate.across_scenarios(sweep), str))
    no_reference = Sweep(
        sweep.root, [r for r in sweep.runs if r.algorithm == "mappo"] + [_run("dsbm", "12v4-calm", 0, [0.2] * 4)], []
    )
    agg = aggregate.across_scenarios(no_reference)
    assert agg.scenarios == ["12v4-calm"] and agg.seeds == {"dsbm": [0], "mappo": [0, 1]} and not agg.improvement


def test_a_baseline_sharing_no_scenario_with_sa_marl_is_left_out_and_no_finished_run_gives_none():
    runs = [_run("samarl", "4v2-calm", 0, [0.9]), _run("mappo", "12v4-calm", 0, [0.4])]
    agg = aggregate.across_scenarios(Sweep(Path("/s"), runs, []))
    assert agg.scenarios == ["4v2-calm"] and list(agg.seeds) == ["samarl"] and not agg.partial
    unfinished = [_run("samarl", "4v2-calm", 0, None), _run("mappo", "4v2-calm", 0, None)]
    assert aggregate.across_scenarios(Sweep(Path("/s"), unfinished, [])) is None


def test_cells_short_of_their_seed_goal_are_named():
    short = seed_shortfalls(_sweep())
    # headline scenarios want 5 seeds, the others 3
    assert "4v2-calm SA-MARL: 3 of 5" in short and "4v2-calm MAPPO: 2 of 5" in short
    assert "6v3-calm SA-MARL: 1 of 3" in short


def test_results_json_has_the_seed_counts_and_the_aggregate(report_dir):
    results = json.loads((report_dir / "results.json").read_text())
    for by_policy in results["scenarios"].values():
        for name, metrics in by_policy.items():
            cell = metrics["accuracy"]
            if cell["over"] == "seeds":
                assert cell["seeds"] == cell["n"] == len(cell["values"]) and cell["seed_goal"] in (3, 5)
            else:
                assert cell["seeds"] is None, name
    across = results["across_scenarios"]
    assert across["metric"] == "accuracy" and across["scenarios"] and "partial" in across
    for entry in [
        *across["algorithms"].values(),
        *(e for p in across["partial"].values() for e in p["algorithms"].values()),
    ]:
        point, low, high = entry["iqm"]
        assert 0.0 <= low <= point <= high <= 1.0


def test_the_convergence_grid_holds_only_the_scales_and_conditions_that_ran():
    assert rep._panel_grid(["4v2-calm", "4v2-interfered"]) == [["4v2-calm"], ["4v2-interfered"]]
    assert rep._panel_grid(["4v2-calm", "12v4-calm"]) == [["4v2-calm", "12v4-calm"]]
    # a scale that ran in one condition only still gets the other condition's panel, saying so
    assert rep._panel_grid(["4v2-calm", "12v4-interfered"]) == [
        ["4v2-calm", "12v4-calm"],
        ["4v2-interfered", "12v4-interfered"],
    ]
    assert rep._panel_grid([]) == []


def test_convergence_is_the_first_evaluation_at_eighty_percent_of_the_last():
    from samarl.experiments.report_cells import convergence_cells, convergence_point

    run = _run("samarl", "4v2-calm", 0, [0.9])
    run.scenario = {"episode": {"max_steps": 400}}
    run.curve = np.array([[1000.0, 0.1], [2000.0, 0.5], [3000.0, 0.75], [4000.0, 0.7], [5000.0, 0.9]])
    assert convergence_point(run) == (3000.0, 7.5)  # 0.75 >= 0.8 * 0.9 = 0.72, first at 3,000 steps
    run.curve = np.array([[1000.0, 0.0]])
    assert convergence_point(run) is None  # nothing to converge to
    other = _run("samarl", "4v2-calm", 1, [0.9])
    other.scenario = {"episode": {"max_steps": 400}}
    other.curve = np.array([[800.0, 0.6], [1600.0, 0.6]])
    rows = convergence_cells(Sweep(Path("/s"), [run, other], []))
    (preset, algo, steps, episodes, final) = rows[0]
    assert (preset, algo) == ("4v2-calm", "samarl") and steps.values == [800.0] and episodes.values == [2.0]


def test_the_report_reads_the_in_training_curve(sweep_dir):
    sweep = rep.load_sweep(sweep_dir, skip=sweep_dir / "report")
    for run in sweep.runs:
        lines = [json.loads(x) for x in (run.path / "eval.jsonl").read_text().splitlines() if x.strip()]
        np.testing.assert_allclose(run.curve, [[r["env_step"], r["accuracy_mean"]] for r in lines])
