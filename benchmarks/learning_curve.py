"""Learning curves side by side: deterministic tracking accuracy on unseen worlds against
environment steps and wall time, for the named algorithms, with the scripted controller on the
same worlds.

    python benchmarks/learning_curve.py --algos samarl mappo --preset 4v2-calm --seeds 0 1 2 \\
        --steps 3000000 --out out/learning/4v2

Every (algorithm, seed) is one `samarl.experiments.train.train` run in OUT/ALGO/seedS, trained
on `--num-envs` worlds and evaluated every `--eval-every` environment steps on the 20 (or
`--eval-episodes`) worlds of seed 1,000,000 + s, which training never draws. `--workers 2` runs
two runs at once, one per core (each with one torch thread). A killed benchmark continues where
it stopped: a finished run is kept, an unfinished one resumes from its checkpoint.

Printed (and written to OUT/learning_curve.json): per algorithm, the accuracy at every evaluation
as the mean over seeds with a 95 % percentile-bootstrap interval (which stays inside [0, 1]), the
mean wall time to that point; the steps, episodes and minutes each seed took to first reach
`--threshold`; and the scripted controller's accuracy on the same evaluation worlds. An
"episode" in the batched setting is one world's 400-step episode: env steps / 400.

`--algo-set KEY=VALUE`, `--set KEY=VALUE` and `--trainer-set KEY=VALUE` apply to every algorithm
(an ablation is one invocation with its own OUT).
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import shutil
import sys
from pathlib import Path
from typing import Any, Sequence

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository root, for `benchmarks`

from benchmarks.common import machine_info  # noqa: E402
from samarl.env.factory import resolve_config  # noqa: E402
from samarl.experiments.runs import write_json_atomic  # noqa: E402
from samarl.experiments.stats import bootstrap_ci  # noqa: E402


def parse_sets(items: Sequence[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise SystemExit(f"expected KEY=VALUE, got {item!r}")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


def run_one(job: dict[str, Any]) -> dict[str, Any]:
    """Train one (algorithm, seed) to the budget, resuming a killed run; returns its summary."""
    import torch

    from samarl.experiments.train import train

    torch.set_num_threads(job["threads"])
    run_dir = Path(job["run_dir"])
    done = run_dir / "summary.json"
    if done.exists():
        return json.loads(done.read_text())
    if run_dir.exists() and not (run_dir / "checkpoint.pt").exists():
        shutil.rmtree(run_dir)  # the logs of a run killed before its first checkpoint: it starts afresh
    summary = train(
        job["algo"],
        job["preset"],
        seed=job["seed"],
        run_dir=run_dir,
        total_env_steps=job["steps"],
        num_envs=job["num_envs"],
        eval_episodes=job["eval_episodes"],
        scenario_overrides=job["set"],
        algo_overrides=job["algo_set"],
        resume=(run_dir / "checkpoint.pt").exists(),
        progress=False,
        trainer_overrides={
            **job["trainer_set"],
            "eval_interval": job["eval_every"],
            "checkpoint_interval": job["checkpoint_every"],
            "torch_threads": job["threads"],
        },
    )
    write_json_atomic(done, {k: v for k, v in summary.items() if k != "last_eval"})
    return summary


def scripted_accuracy(preset: str, overrides: dict[str, Any], seed: int, episodes: int) -> float:
    """The scripted controller's mean accuracy on the in-training evaluation worlds of `seed`."""
    from samarl.env.scripted import ScriptedController
    from samarl.env.tracking_env import TrackingEnv
    from samarl.experiments.evaluate import run_episodes
    from samarl.experiments.train import EVAL_SEED_OFFSET

    env = TrackingEnv(resolve_config(preset, overrides), num_envs=episodes, seed=EVAL_SEED_OFFSET + seed)
    metrics, _ = run_episodes(env, ScriptedController.for_env(env), seed=EVAL_SEED_OFFSET + seed)
    return float(np.nanmean(metrics["accuracy"]))


def read_curve(run_dir: Path) -> list[dict[str, float]]:
    path = run_dir / "eval.jsonl"
    if not path.exists():
        return []
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    return [
        {"env_step": r["env_step"], "wall_s": r.get("wall_s", math.nan), "accuracy": r["accuracy_mean"]} for r in rows
    ]


def first_reach(curve: list[dict[str, float]], threshold: float, episode_steps: int) -> dict[str, float] | None:
    for row in curve:
        if row["accuracy"] >= threshold:
            return {
                "env_steps": row["env_step"],
                "episodes": row["env_step"] / episode_steps,
                "minutes": row["wall_s"] / 60,
            }
    return None


def _finite(x: float) -> float | None:
    """An interval end for JSON: None where it is unbounded (one seed)."""
    return x if math.isfinite(x) else None


def _interval(low: float | None, high: float | None) -> str:
    return "(one seed)" if low is None else f"[{low:.3f}, {high:.3f}]"


def summarise(
    curves: dict[str, dict[int, list[dict[str, float]]]], threshold: float, episode_steps: int
) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for algo, by_seed in curves.items():
        steps = sorted({row["env_step"] for curve in by_seed.values() for row in curve})
        points = []
        for step in steps:
            rows = [row for curve in by_seed.values() for row in curve if row["env_step"] == step]
            s = bootstrap_ci([r["accuracy"] for r in rows], 0.0, 1.0)
            points.append(
                {
                    "env_step": step,
                    "seeds": s.n,
                    "accuracy": s.mean,
                    "low": _finite(s.low),
                    "high": _finite(s.high),
                    "wall_s": float(np.mean([r["wall_s"] for r in rows])),
                }
            )
        reach = {seed: first_reach(curve, threshold, episode_steps) for seed, curve in by_seed.items()}
        final = [curve[-1]["accuracy"] for curve in by_seed.values() if curve]
        f = bootstrap_ci(final, 0.0, 1.0)
        out[algo] = {
            "curve": points,
            "reach": reach,
            "final": {"accuracy": f.mean, "low": _finite(f.low), "high": _finite(f.high), "seeds": f.n},
        }
    return out


def print_table(result: dict[str, Any], scripted: dict[int, float], threshold: float) -> None:
    for algo, res in result["algorithms"].items():
        print(
            f"\n{algo} on {result['preset']} ({result['num_envs']} worlds); accuracy, mean [95 % bootstrap] over seeds"
        )
        print("| env steps | episodes | wall min | seeds | accuracy |")
        print("|---:|---:|---:|---:|---|")
        for p in res["curve"]:
            print(
                f"| {p['env_step']:,} | {p['env_step'] / result['episode_steps']:,.0f} | {p['wall_s'] / 60:.1f} | "
                f"{p['seeds']} | {p['accuracy']:.3f} {_interval(p['low'], p['high'])} |"
            )
        for seed, r in res["reach"].items():
            text = (
                "not reached"
                if r is None
                else (f"{r['env_steps']:,} env steps, {r['episodes']:,.0f} episodes, {r['minutes']:.1f} min")
            )
            print(f"seed {seed}: first evaluation at >= {threshold}: {text}")
    s = bootstrap_ci(list(scripted.values()), 0.0, 1.0)
    print(
        f"\nscripted controller on the same worlds: {s.mean:.3f} {_interval(_finite(s.low), _finite(s.high))} "
        f"(seeds {', '.join(map(str, scripted))})"
    )


def plot(results: Sequence[dict[str, Any]], path: Path, labels: Sequence[str] | None = None) -> Path:
    """Accuracy against environment steps and against wall minutes: each algorithm's mean over
    seeds with its 95 % bootstrap band, the scripted controller as a dashed line. `results` are
    learning_curve.json payloads (several invocations, such as ablations, on one figure)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for k, result in enumerate(results):
        for algo, res in result["algorithms"].items():
            label = algo if labels is None else f"{labels[k]}: {algo}"
            x = np.array([p["env_step"] for p in res["curve"]]) / 1e6
            minutes = np.array([p["wall_s"] for p in res["curve"]]) / 60
            y = np.array([p["accuracy"] for p in res["curve"]])
            lo = np.array([p["accuracy"] if p["low"] is None else p["low"] for p in res["curve"]])
            hi = np.array([p["accuracy"] if p["high"] is None else p["high"] for p in res["curve"]])
            n = max(p["seeds"] for p in res["curve"])
            for ax, xs in ((axes[0], x), (axes[1], minutes)):
                (line,) = ax.plot(xs, y, label=f"{label} ({n} seeds)")
                ax.fill_between(xs, lo, hi, color=line.get_color(), alpha=0.2)
    scripted = np.mean(list(results[0]["scripted"].values()))
    for ax in axes:
        ax.axhline(scripted, color="k", ls="--", lw=1, label=f"scripted controller ({scripted:.2f})")
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
    axes[0].set_xlabel("environment steps (millions)")
    axes[1].set_xlabel("wall minutes (mean over seeds)")
    axes[0].set_ylabel("tracking accuracy, unseen worlds")
    axes[0].legend(loc="lower right", fontsize=8)
    worlds = sorted({r["num_envs"] for r in results})
    fig.suptitle(
        f"{results[0]['preset']}, {' / '.join(map(str, worlds))} worlds: mean and 95 % bootstrap interval over seeds"
    )
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    p = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--algos", nargs="+", default=["samarl"])
    p.add_argument("--preset", default="4v2-calm")
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    p.add_argument("--steps", type=int, default=3_000_000, help="environment steps per run")
    p.add_argument("--num-envs", type=int, default=256, help="worlds per run (the on-policy core's default_num_envs)")
    p.add_argument("--eval-every", type=int, default=262_144, help="environment steps between evaluations")
    p.add_argument("--eval-episodes", type=int, default=20)
    p.add_argument("--checkpoint-every", type=int, default=1_048_576)
    p.add_argument("--threshold", type=float, default=0.85)
    p.add_argument("--workers", type=int, default=1, help="runs at once (processes)")
    p.add_argument("--threads", type=int, default=1, help="torch threads per run")
    p.add_argument("--algo-set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument(
        "--trainer-set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="trainer settings other than the evaluation and checkpoint intervals and threads "
        "(warmup_steps, updates_per_step: the off-policy algorithms' collection)",
    )
    p.add_argument("--out", default="out/learning_curve")
    p.add_argument("--plot", metavar="PNG", help="also draw the curves to this file")
    p.add_argument(
        "--combine",
        nargs="+",
        metavar="JSON",
        help="draw these learning_curve.json files on one figure (--plot) and stop; no training",
    )
    p.add_argument("--labels", nargs="+", help="one label per --combine file")
    args = p.parse_args(argv)
    if args.combine:
        if not args.plot or (args.labels and len(args.labels) != len(args.combine)):
            raise SystemExit("--combine needs --plot, and one --labels entry per file if labels are given")
        results = [json.loads(Path(f).read_text()) for f in args.combine]
        print(f"figure: {plot(results, Path(args.plot), args.labels)}")
        return {"combined": args.combine}
    if args.steps < 1 or args.num_envs < 1 or args.eval_every < 1 or args.workers < 1 or args.threads < 1:
        raise SystemExit("--steps, --num-envs, --eval-every, --workers and --threads must be positive")
    out = Path(args.out)
    scenario, algo_set, trainer_set = parse_sets(args.set), parse_sets(args.algo_set), parse_sets(args.trainer_set)
    fixed = {"eval_interval", "checkpoint_interval", "torch_threads"} & set(trainer_set)
    if fixed:
        raise SystemExit(f"--trainer-set {', '.join(sorted(fixed))}: use --eval-every, --checkpoint-every, --threads")
    cfg = resolve_config(args.preset, scenario)  # a bad preset or --set fails here, before any training
    jobs = [
        {
            "algo": a,
            "seed": s,
            "preset": args.preset,
            "steps": args.steps,
            "num_envs": args.num_envs,
            "eval_every": args.eval_every,
            "eval_episodes": args.eval_episodes,
            "checkpoint_every": args.checkpoint_every,
            "threads": args.threads,
            "set": scenario,
            "algo_set": algo_set,
            "trainer_set": trainer_set,
            "run_dir": str(out / a / f"seed{s}"),
        }
        for a in args.algos
        for s in args.seeds
    ]
    if args.workers > 1:
        with multiprocessing.get_context("spawn").Pool(args.workers) as pool:
            pool.map(run_one, jobs, chunksize=1)
    else:
        for job in jobs:
            run_one(job)
    curves = {a: {s: read_curve(out / a / f"seed{s}") for s in args.seeds} for a in args.algos}
    episode_steps = cfg.episode.max_steps
    scripted = {s: scripted_accuracy(args.preset, scenario, s, args.eval_episodes) for s in args.seeds}
    result = {
        "preset": args.preset,
        "num_envs": args.num_envs,
        "steps": args.steps,
        "seeds": args.seeds,
        "episode_steps": episode_steps,
        "threshold": args.threshold,
        "workers": args.workers,
        "threads": args.threads,
        "set": scenario,
        "algo_set": algo_set,
        "trainer_set": trainer_set,
        "machine": machine_info(("torch",)),
        "algorithms": summarise(curves, args.threshold, episode_steps),
        "scripted": scripted,
    }
    write_json_atomic(out / "learning_curve.json", result)
    print_table(result, scripted, args.threshold)
    if args.plot:
        print(f"figure: {plot([result], Path(args.plot))}")
    return result


if __name__ == "__main__":
    main()
