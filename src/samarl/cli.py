"""The `samarl` command line."""

from __future__ import annotations

import argparse
import json
import os
import sys
from typing import TypeAlias

import torch

from samarl.algos.registry import ALGORITHMS
from samarl.env.config import ConfigError, parse_cli_override
from samarl.extras import MissingExtra
from samarl.experiments.defaults import DEMO_NUM_ENVS, DEMO_STEPS


def _overrides(items: list[str] | None) -> dict:
    return dict(parse_cli_override(text) for text in (items or []))


def _count(text: str) -> int:
    """An argparse type: a whole number of at least 1 (steps, worlds, episodes, seeds, workers, threads)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number of at least 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number of at least 1, got {value}")
    return value


def _add_repeatable(p: argparse.ArgumentParser, flag: str, dest: str, help: str) -> None:
    """A repeatable KEY=VALUE option (--set, --algo-set, --trainer-set)."""
    p.add_argument(flag, dest=dest, action="append", metavar="KEY=VALUE", help=help)


def _add_device(p: argparse.ArgumentParser, threads_help: str = "torch CPU threads") -> None:
    p.add_argument("--device", default="cpu")
    p.add_argument("--threads", type=_count, default=1, help=threads_help)


def _add_common(p: argparse.ArgumentParser) -> None:
    """The options of the commands that build one scenario: demo, evaluate, train."""
    p.add_argument("--preset", default="4v2-calm", help="scenario preset (see `samarl scenarios`)")
    _add_repeatable(
        p, "--set", "overrides", "override a configuration field, e.g. --set reward.w_track=2.0 (repeatable)"
    )
    p.add_argument("--seed", type=int, default=0)
    _add_device(
        p,
        "torch CPU threads (default 1: the batched kernels are small, and on a busy "
        "machine more threads mostly wait for each other; see docs/performance.md)",
    )


def cmd_scenarios(args: argparse.Namespace) -> int:
    from samarl.env.config import load_config, preset_names

    header = f"{'preset':<18}{'AUVs':>5}{'targets':>8}{'clusters':>9}{'arena m':>9}{'current m/s':>12}{'vortices':>9}{'sonar noise':>12}{'network':>9}"
    print(header)
    print("-" * len(header))
    for name in preset_names():
        c = load_config(name)
        print(
            f"{name:<18}{c.episode.n_auvs:>5}{c.episode.n_targets:>8}{c.n_clusters:>9}{c.world.arena.size_m:>9.0f}"
            f"{c.world.currents.max_speed_m_s:>12.2f}{c.world.currents.vortex_count:>9}"
            f"{c.perception.active.noise_scale:>11.1f}x{c.network.kind:>9}"
        )
    print("\nA bare scale ('4v2') means '<scale>-calm'. Override any field with --set section.field=value.")
    return 0


def _policy(name: str, env):
    from samarl.env.scripted import ScriptedController, uniform_random_policy

    if name == "scripted":
        return ScriptedController.for_env(env)
    if name == "random":
        return uniform_random_policy(env.device, 12345)  # the same draws at every --seed (docs' tables)
    if name == "idle":
        return lambda obs: torch.zeros(obs.shape[:-1] + (3,), device=obs.device)
    raise ConfigError(f"unknown policy {name!r}; allowed: scripted, random, idle")


def _print_summary(title: str, metrics: dict) -> None:
    from samarl.experiments.evaluate import summarize

    print(title)
    for k, s in summarize(metrics).items():
        print(f"  {k:<22} {s}")


def cmd_evaluate(args: argparse.Namespace) -> int:
    from samarl.env.factory import make_env
    from samarl.experiments.evaluate import run_episodes

    env = make_env(
        args.preset, num_envs=args.episodes, device=args.device, seed=args.seed, overrides=_overrides(args.overrides)
    )
    metrics, _ = run_episodes(env, _policy(args.policy, env), seed=args.seed)
    _print_summary(f"{args.policy} policy on {env.cfg.name}, {args.episodes} episodes, seed {args.seed}:", metrics)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({k: v.tolist() for k, v in metrics.items()}, fh, indent=1)
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from samarl.experiments.demo import run_demo

    if args.steps < args.num_envs:
        raise ConfigError(f"--steps {args.steps} is less than one batched step of --num-envs {args.num_envs}")
    seeds = tuple(range(args.seed, args.seed + args.seeds))
    result = run_demo(
        args.out,
        preset=args.preset,
        steps=args.steps,
        seeds=seeds,
        num_envs=args.num_envs,
        episodes=args.episodes,
        scenario_overrides=_overrides(args.overrides),
        workers=args.workers,
        progress=not args.no_progress,
    )
    print(
        f"\nfinal evaluation on the unseen worlds of each of the {len(seeds)} training seeds, {args.episodes} "
        "episodes each: mean over seeds [95 % bootstrap interval over seeds]; each policy ran on the same worlds"
    )
    print(result["table"])
    print("\nwritten:")
    for name in ("replay", "replay_scripted", "convergence_demo", "accuracy_polar", "snapshot_4v2"):
        for path in result["written"].get(name, []):
            print(f"  {path}")
    print(f"  {os.path.join(args.out, 'report', 'results.md')} (tables and every figure of the report)")
    print("open replay.html in a browser (it works offline); `samarl view RUN` draws another episode")
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    from samarl.experiments.train import train

    trainer_overrides = _overrides(args.trainer_overrides)
    if args.init_from is not None:
        trainer_overrides["init_from"] = args.init_from
    recorded = _resumed_run(args)
    algo = args.algo or recorded.get("algorithm")
    if algo is None:
        raise ConfigError(
            f"--algo is required (one of: {', '.join(ALGORITHMS)}), except with --resume "
            "--run-dir DIR of a run that has one"
        )
    preset = args.preset or recorded.get("preset") or "4v2-calm"
    seed = args.seed if args.seed is not None else int(recorded.get("trainer", {}).get("seed", 0))
    run_dir = args.run_dir or f"runs/{algo}-{preset}-s{seed}"
    if args.resume and not os.path.exists(os.path.join(run_dir, "checkpoint.pt")):
        print(f"samarl: no checkpoint in {run_dir} to resume from: starting a new run there", file=sys.stderr)
    if recorded and seed != int(recorded["trainer"]["seed"]):
        raise ConfigError(
            f"cannot resume {run_dir}: seed (--seed): the run has {recorded['trainer']['seed']}, given {seed}"
        )
    summary = train(
        algo,
        preset,
        seed=seed,
        run_dir=run_dir,
        total_env_steps=args.steps,
        num_envs=args.num_envs,
        eval_episodes=args.eval_episodes,
        scenario_overrides=_overrides(args.overrides),
        algo_overrides=_overrides(args.algo_overrides),
        trainer_overrides=trainer_overrides,
        device=args.device,
        resume=args.resume,
    )
    print(json.dumps(summary, indent=2, default=float))
    return 0


def _resumed_run(args: argparse.Namespace) -> dict:
    """run.json of the run `--resume --run-dir DIR` continues (its algorithm, preset and seed stand
    in for the options not given), or {} for a new run."""
    from samarl.experiments.files import RUN_JSON, read_run_json

    if not (
        args.resume
        and args.run_dir
        and os.path.exists(os.path.join(args.run_dir, "checkpoint.pt"))
        and os.path.exists(os.path.join(args.run_dir, RUN_JSON))
    ):
        return {}  # a new run, or a damaged one whose missing run.json train() names
    return read_run_json(args.run_dir)


def cmd_summarize(args: argparse.Namespace) -> int:
    from samarl.experiments.report import ReportError
    from samarl.experiments.summaries import summarize

    try:
        written = summarize(args.dir, args.out, complete_only=args.complete_only)
    except ReportError as exc:
        print(f"samarl summarize: {exc}", file=sys.stderr)
        return 2
    print(f"{len(written)} runs summarised in {args.out}")
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from samarl.experiments.report import ReportError, write_report

    torch.set_num_threads(1)  # the snapshots regenerate small worlds; more threads only wait
    try:
        written = write_report(args.dir, args.out)
    except ReportError as exc:
        print(f"samarl report: {exc}", file=sys.stderr)
        return 2
    for paths in written.values():
        print("\n".join(str(p) for p in paths))
    return 0


def cmd_eval(args: argparse.Namespace) -> int:
    from samarl.env.factory import resolve_config
    from samarl.experiments import final_eval
    from samarl.experiments.runs import read_scenario, training_seed

    if args.episodes < final_eval.DEFAULT_EPISODES:
        print(
            f"samarl eval: {args.episodes} episodes; the headline metric asks for at least "
            f"{final_eval.DEFAULT_EPISODES} (docs/environment.md: Metrics)",
            file=sys.stderr,
        )
    options = {"episodes": args.episodes, "trajectories": not args.no_trajectories, "device": args.device}
    if args.policy == "checkpoint":
        if args.run is None:
            raise ConfigError(
                "samarl eval needs RUN, a run directory with checkpoint.pt "
                "(or --policy scripted|random with --preset and --out)"
            )
        if args.preset:  # the run's policy on another scenario, written to a directory of its own
            if args.out is None:
                raise ConfigError(
                    f"RUN with --preset {args.preset} evaluates the run's policy on another scenario: give --out DIR"
                )
            cfg = resolve_config(args.preset, _overrides(args.overrides))
            record = final_eval.evaluate_transfer(args.run, args.out, cfg, seed=args.seed, **options)
            out = args.out
        elif args.overrides or args.out:
            raise ConfigError(
                "--set and --out go with --preset (the run's policy on another scenario) or with --policy "
                "scripted|random: a trained policy is evaluated on its run's scenario.json and written into RUN"
            )
        else:
            record = final_eval.evaluate_run(args.run, seed=args.seed, **options)
            out = args.run
    else:
        if args.out is None:
            raise ConfigError(f"--policy {args.policy} writes a directory of its own: give --out DIR")
        if args.run is not None:
            if args.preset or args.overrides:
                raise ConfigError(
                    "with RUN the baseline runs on the run's scenario.json; --preset and --set "
                    "are for a baseline without RUN"
                )
            cfg, seed = read_scenario(args.run), final_eval.final_eval_seed(training_seed(args.run))
        else:
            cfg, seed = (
                resolve_config(args.preset or "4v2-calm", _overrides(args.overrides)),
                final_eval.FINAL_EVAL_SEED_OFFSET,
            )
        record = final_eval.evaluate_baseline(
            args.policy, args.out, cfg, seed=seed if args.seed is None else args.seed, **options
        )
        out = args.out
    _print_summary(
        f"{record['policy']} policy on {record['scenario']}, {record['episodes']} episodes, seed "
        f"{record['seed']}, checkpoint at {record['checkpoint_env_steps']} env steps:",
        final_eval.metric_arrays(record),
    )
    print(
        f"written to {os.path.join(out, 'eval_final.json')}"
        + (f" and {os.path.join(out, 'trajectories.npz')}" if record["trajectories"] else "")
    )
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from samarl.experiments.runs import export_policy

    out = export_policy(args.run, args.out)
    size = (out / "checkpoint.pt").stat().st_size
    print(
        f"policy of {args.run} written to {out} (checkpoint.pt {size / 1024:.0f} KiB, loads weights-only); "
        f"`samarl eval {out}` evaluates it"
    )
    return 0


def cmd_view(args: argparse.Namespace) -> int:
    from samarl.experiments.final_eval import write_episode_replay

    path = write_episode_replay(args.run, args.episode, args.out, device=args.device)
    print(f"interactive 3-D replay written to {path} (open it in a browser; works offline)")
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    from samarl.experiments.sweep import load_grid, parse_list, parse_seeds, sweep

    grid = load_grid(
        args.grid,
        algos=None if args.algos is None else parse_list(args.algos),
        presets=None if args.presets is None else parse_list(args.presets),
        seeds=None if args.seeds is None else parse_seeds(args.seeds),
        steps=args.steps,
        num_envs=args.num_envs,
        eval_episodes=args.eval_episodes,
        scenario_set=_overrides(args.overrides),
        algo_set=_overrides(args.algo_overrides),
        trainer_set=_overrides(args.trainer_overrides),
    )
    result = sweep(
        grid,
        args.out,
        backend=args.backend,
        workers=args.workers,
        address=args.address,
        device=args.device,
        progress=not args.no_progress,
    )
    return 1 if result.failed else 0


def cmd_robustness(args: argparse.Namespace) -> int:
    from samarl.experiments.robustness import robustness

    command = "samarl robustness " + " ".join(args.runs) + f" --out {args.out} --episodes {args.episodes}"
    result = robustness(args.runs, args.out, episodes=args.episodes, workers=args.workers, command=command)
    for block in result["policies"]:
        print(f"{block['label']} on {block['scenario']} ({len(block['seeds'])} seeds):")
        for line in block["goals"]:
            print(f"  {line}")
    print(f"written to {os.path.join(args.out, 'robustness.md')} and robustness.json")
    return 0


Subparsers: TypeAlias = "argparse._SubParsersAction[argparse.ArgumentParser]"


def _add_demo(sub: Subparsers) -> None:
    p = sub.add_parser(
        "demo",
        help="the main job: train SA-MARL for a few minutes, compare it with the scripted "
        "controller and a random policy, write figures and 3-D replays",
    )
    _add_common(p)
    p.add_argument("--steps", type=_count, default=DEMO_STEPS, help="environment steps per seed")
    p.add_argument("--seeds", type=_count, default=2, help="training seeds, SEED to SEED+SEEDS-1, one process each")
    p.add_argument("--num-envs", type=_count, default=DEMO_NUM_ENVS, help="worlds stepped together per seed")
    p.add_argument("--episodes", type=_count, default=20, help="final evaluation episodes per policy")
    p.add_argument("--workers", type=_count, default=None, help="processes (default: one per seed)")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--out", default="out/demo")
    p.set_defaults(func=cmd_demo)


def _add_evaluate(sub: Subparsers) -> None:
    p = sub.add_parser("evaluate", help="evaluate a non-learning policy (scripted, random, idle) on a preset")
    _add_common(p)
    p.add_argument("--policy", default="scripted")
    p.add_argument("--episodes", type=_count, default=20)
    p.add_argument("--json", help="write per-episode metrics to this JSON file")
    p.set_defaults(func=cmd_evaluate)


def _add_train(sub: Subparsers) -> None:
    p = sub.add_parser("train", help="train an algorithm on a preset (resumable)")
    _add_common(p)
    # With --resume --run-dir, the run's own algorithm, preset, seed, scenario, worlds and
    # hyperparameters are used where not given (and a contradicting one is refused).
    p.set_defaults(preset=None, seed=None)
    p.add_argument("--algo", metavar="ALGO", help=f"one of: {', '.join(ALGORITHMS)} (required for a new run)")
    p.add_argument("--steps", type=_count, default=100_000, help="environment steps (transitions summed over envs)")
    p.add_argument(
        "--num-envs",
        type=_count,
        default=None,
        help="worlds stepped together (default: the algorithm's, 256 for samarl and mappo, 16 for the "
        "off-policy algorithms)",
    )
    p.add_argument("--eval-episodes", type=_count, default=None, help="episodes per evaluation (default 20)")
    p.add_argument("--run-dir", help="run directory (default runs/ALGO-PRESET-sSEED)")
    p.add_argument("--resume", action="store_true", help="continue from the run directory's last checkpoint")
    p.add_argument(
        "--init-from",
        metavar="RUN",
        help="start from the trained policy of run directory RUN (samarl, mappo: the same algorithm on a "
        "scenario with the same observation size, any team size; the critic starts fresh)",
    )
    _add_repeatable(
        p, "--algo-set", "algo_overrides", "override an algorithm hyperparameter, e.g. --algo-set batch_size=256"
    )
    _add_repeatable(
        p, "--trainer-set", "trainer_overrides", "override a trainer setting, e.g. --trainer-set warmup_steps=2000"
    )
    p.set_defaults(func=cmd_train)


def _add_export(sub: Subparsers) -> None:
    p = sub.add_parser(
        "export",
        help="write a run's trained policy alone (networks and normalisers, kilobytes, "
        "weights-only) as a run directory of its own",
    )
    p.add_argument("run", metavar="RUN", help="run directory with checkpoint.pt")
    p.add_argument("--out", required=True, help="directory to write (run.json, scenario.json, checkpoint.pt)")
    p.set_defaults(func=cmd_export)


def _add_eval(sub: Subparsers) -> None:
    p = sub.add_parser("eval", help="final evaluation of a run (eval_final.json, trajectories.npz), or of a baseline")
    p.add_argument("run", metavar="RUN", nargs="?", help="run directory (from samarl train or samarl sweep)")
    p.add_argument("--episodes", type=_count, default=20, help="evaluation episodes (default 20, the metric's minimum)")
    p.add_argument("--seed", type=int, help="evaluation seed (default 2000000 + the run's training seed)")
    p.add_argument("--no-trajectories", action="store_true", help="do not write trajectories.npz")
    p.add_argument(
        "--policy",
        choices=("checkpoint", "scripted", "random"),
        default="checkpoint",
        help="checkpoint: RUN's trained policy; scripted or random: a baseline written to --out",
    )
    p.add_argument(
        "--preset",
        help="scenario of a baseline without RUN (default 4v2-calm), or another scenario for RUN's policy "
        "(the same observation size, any team size; no further training; with --out)",
    )
    _add_repeatable(p, "--set", "overrides", "override a field of the --preset scenario (repeatable)")
    p.add_argument("--out", help="directory a baseline's, or RUN's policy's on --preset, evaluation is written to")
    _add_device(p)
    p.set_defaults(func=cmd_eval)


def _add_view(sub: Subparsers) -> None:
    p = sub.add_parser("view", help="interactive 3-D replay (HTML) of one evaluated episode of a run")
    p.add_argument("run", metavar="RUN", help="run directory (evaluated first when trajectories.npz is missing)")
    p.add_argument("--episode", type=int, default=0, help="which evaluated episode (default 0)")
    p.add_argument("--out", help="HTML file (default RUN/replay_episodeN.html)")
    _add_device(p)
    p.set_defaults(func=cmd_view)


def _add_robustness(sub: Subparsers) -> None:
    p = sub.add_parser(
        "robustness",
        help="trained runs and the scripted controller under packet loss, dying "
        "AUVs, stronger currents, a weaker sonar and the ideal network (resumable)",
    )
    p.add_argument("runs", metavar="RUN", nargs="+", help="trained run directories (one per algorithm and seed)")
    p.add_argument(
        "--out",
        default="docs/results",
        help="output folder: robustness.md, robustness.json and "
        "robustness/, one file per evaluation (default docs/results)",
    )
    p.add_argument("--episodes", type=_count, default=20, help="unseen worlds per seed and condition (default 20)")
    p.add_argument("--workers", type=_count, default=1, help="evaluations at once (processes)")
    p.set_defaults(func=cmd_robustness)


def _add_sweep(sub: Subparsers) -> None:
    p = sub.add_parser("sweep", help="train and evaluate a grid of runs (algorithm x preset x seed); resumable")
    p.add_argument("--grid", help="TOML grid file (docs/pipeline.md); the options below replace its values")
    p.add_argument("--out", default="runs/sweep", help="sweep directory (default runs/sweep)")
    p.add_argument("--algos", help="comma-separated algorithm names, e.g. maddpg,samarl")
    p.add_argument("--presets", help="comma-separated presets, e.g. 4v2-calm,12v4-calm")
    p.add_argument("--seeds", help="comma-separated training seeds, e.g. 0,1,2")
    # The counts below are plain integers on purpose: the grid checks them with the file's values
    # and names the grid key in its error (samarl.experiments.sweep.load_grid).
    p.add_argument("--steps", type=int, help="environment steps of each run (default 100000)")
    p.add_argument("--num-envs", type=int, help="training environments per run (default: each algorithm's, as train)")
    p.add_argument("--eval-episodes", type=int, help="episodes of every evaluation (default 20)")
    _add_repeatable(p, "--set", "overrides", "override a scenario field of every run (repeatable)")
    _add_repeatable(p, "--algo-set", "algo_overrides", "override a hyperparameter of every algorithm (repeatable)")
    _add_repeatable(p, "--trainer-set", "trainer_overrides", "override a trainer setting of every run (repeatable)")
    p.add_argument(
        "--backend",
        choices=("local", "ray"),
        default="local",
        help="local: worker processes on this machine; ray: Ray tasks (pip install 'samarl[ray]')",
    )
    p.add_argument("--workers", type=int, help="CPUs to keep busy (default: every core this process may use)")
    p.add_argument("--address", help="Ray cluster address (ray backend; default: a local Ray instance)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_sweep)


def _add_report(sub: Subparsers) -> None:
    p = sub.add_parser("report", help="figures and results tables of a sweep directory DIR/ALGO/PRESET/seedS/")
    p.add_argument("dir", metavar="DIR")
    p.add_argument("--out", help="output folder (default DIR/report)")
    p.set_defaults(func=cmd_report)


def _add_summarize(sub: Subparsers) -> None:
    p = sub.add_parser(
        "summarize",
        help="a sweep directory reduced to what `samarl report` reads, small enough to commit",
    )
    p.add_argument("dir", metavar="DIR", help="the sweep directory DIR/ALGO/PRESET/seedS/")
    p.add_argument("--out", required=True, help="the folder of the summaries (then: samarl report OUT)")
    p.add_argument(
        "--complete-only", action="store_true", help="leave out the runs still training (no eval_final.json yet)"
    )
    p.set_defaults(func=cmd_summarize)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="samarl",
        description="Multi-AUV multi-target tracking over acoustic ad-hoc networks with scene-adaptive MARL.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    p = sub.add_parser("scenarios", help="list the scenario presets with their key numbers")
    p.set_defaults(func=cmd_scenarios)
    # One builder per command, in the order `samarl --help` lists them.
    for add in (
        _add_demo,
        _add_evaluate,
        _add_train,
        _add_export,
        _add_eval,
        _add_view,
        _add_robustness,
        _add_sweep,
        _add_report,
        _add_summarize,
    ):
        add(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    if getattr(args, "threads", None):
        torch.set_num_threads(args.threads)
    try:
        code = int(args.func(args) or 0)
        sys.stdout.flush()  # here, so that a reader gone early is handled below, not at exit
        return code
    except (ConfigError, MissingExtra) as exc:
        print(f"samarl: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # The reader of stdout left (`samarl scenarios | head`): stop quietly, as Unix tools do.
        # stdout is pointed at /dev/null so that Python's final flush does not fail again.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141  # 128 + SIGPIPE, what a shell reports for a tool killed by a broken pipe


if __name__ == "__main__":
    sys.exit(main())
