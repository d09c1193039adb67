"""Sweeps: a grid of training runs (algorithm × preset × seed), each trained and then evaluated.

    SWEEP_DIR/sweep.json                   the grid and the state of every run
    SWEEP_DIR/ALGO/PRESET/seedS/           a `samarl train` run directory, then eval_final.json

A run is *complete* when its eval_final.json exists and its checkpoint reached the budget
(`checkpoint_env_steps >= steps`: the trainer stops at the first multiple of num_envs at or past
the budget, MA-A3C up to one segment past it); complete runs are skipped. A run with a
checkpoint that is not complete is resumed from it (`train(..., resume=True)`, which also
extends it to a larger budget); a run without a checkpoint starts afresh in an empty directory.
Every run ends with its final evaluation (samarl.experiments.final_eval) on `eval_episodes`
episodes.

The whole grid is validated before any run starts: algorithm and preset names, seeds, every
algorithm's hyperparameters and the trainer settings. docs/pipeline.md has the grid file format.

Backends: `local` runs each run in a process of its own, at most `workers` CPUs busy at once
(a run takes one CPU, an MA-A3C run one per worker process); `ray` submits the same runs as Ray
tasks (samarl.experiments.ray_backend). Both write the same layout.
"""

from __future__ import annotations

import dataclasses
import json
import multiprocessing as mp
import os
import shutil
import time
import tomllib
import traceback
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import Any, Callable, Literal, Mapping

import torch
from pydantic import Field, ValidationError
from tqdm import tqdm

from samarl.algos.core.algorithm import SelfCollecting
from samarl.algos.core.base import OffPolicyAlgorithm
from samarl.algos.core.trainer import TrainerConfig
from samarl.algos.maa3c import default_worker_count
from samarl.algos.registry import ALGORITHMS, algorithm_class, algorithm_config
from samarl.configbase import StrictModel
from samarl.env.config import ConfigError, deep_merge, dotted_to_nested, format_validation_error
from samarl.env.factory import resolve_config
from samarl.experiments.final_eval import evaluate_run
from samarl.experiments.runs import CHECKPOINT, EVAL_FINAL, TRAJECTORIES, RunError, read_json, write_json_atomic
from samarl.experiments.train import EVAL_SEED_OFFSET, train
from samarl.processes import exit_with_parent

SWEEP_JSON = "sweep.json"
BACKENDS = ("local", "ray")
GRID_OWNED_TRAINER_KEYS = ("total_env_steps", "num_envs", "eval_episodes", "seed", "run_dir", "progress")
"""Trainer settings the grid sets itself (steps, num_envs, eval_episodes, seeds, the layout)."""
AXES = ("algos", "presets", "seeds", "steps")
"""Grid fields that may change between invocations on one sweep directory; the others define
what a run directory holds, so they must stay as sweep.json records them."""


# ---------------------------------------------------------------------------- the grid


class AlgoOverrides(StrictModel):
    algo_set: dict[str, Any] = Field(default_factory=dict, description="hyperparameters of this algorithm")
    trainer_set: dict[str, Any] = Field(default_factory=dict, description="trainer settings for this algorithm")


class Grid(StrictModel):
    """A sweep grid as the TOML file writes it (`set` is the scenario overrides' key)."""

    algos: list[str] = Field(default_factory=list)
    presets: list[str] = Field(default_factory=list)
    seeds: list[int] = Field(default_factory=list)
    steps: int = Field(100_000, ge=1, description="environment steps of each run")
    num_envs: int | None = Field(
        None, ge=1, description="training environments stepped together; None: each algorithm's default_num_envs"
    )
    eval_episodes: int = Field(20, ge=1, description="episodes of the in-training and the final evaluation")
    scenario_set: dict[str, Any] = Field(default_factory=dict, alias="set", description="scenario overrides")
    algo_set: dict[str, Any] = Field(default_factory=dict, description="hyperparameters of every algorithm")
    trainer_set: dict[str, Any] = Field(default_factory=dict, description="trainer settings of every run")
    per_algo: dict[str, AlgoOverrides] = Field(default_factory=dict)

    def record(self) -> dict[str, Any]:
        return self.model_dump(mode="json", by_alias=True)


def load_grid(
    path: str | os.PathLike | None = None,
    *,
    algos: list[str] | None = None,
    presets: list[str] | None = None,
    seeds: list[int] | None = None,
    steps: int | None = None,
    num_envs: int | None = None,
    eval_episodes: int | None = None,
    scenario_set: Mapping[str, Any] | None = None,
    algo_set: Mapping[str, Any] | None = None,
    trainer_set: Mapping[str, Any] | None = None,
) -> Grid:
    """The grid of a TOML file (or none), with the given values replacing the file's and the
    given overrides merged over the file's."""
    data: dict[str, Any] = {}
    if path is not None:
        try:
            data = tomllib.loads(Path(path).read_text())
        except OSError as exc:
            raise ConfigError(f"cannot read grid file {path}: {exc.strerror}") from None
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"grid file {path} is not valid TOML: {exc}") from None
    for key, value in (
        ("algos", algos),
        ("presets", presets),
        ("seeds", seeds),
        ("steps", steps),
        ("num_envs", num_envs),
        ("eval_episodes", eval_episodes),
    ):
        if value is not None:
            data[key] = value
    for key, value in (("set", scenario_set), ("algo_set", algo_set), ("trainer_set", trainer_set)):
        if not isinstance(data.get(key, {}), Mapping):
            raise ConfigError(f"grid key {key!r} must be a table of overrides, got {data[key]!r}")
        data[key] = deep_merge(dotted_to_nested(data.get(key, {})), dotted_to_nested(value or {}))
    try:
        return Grid.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(f"grid{f' file {path}' if path else ''}", exc, Grid)) from None


def parse_list(text: str) -> list[str]:
    """'a,b, c' -> ['a', 'b', 'c'] (the command line's form of a grid axis)."""
    return [item.strip() for item in text.split(",") if item.strip()]


def parse_seeds(text: str) -> list[int]:
    seeds = []
    for item in parse_list(text):
        try:
            seeds.append(int(item))
        except ValueError:
            raise ConfigError(f"seed {item!r} is not an integer; write seeds as --seeds 0,1,2") from None
    return seeds


# ---------------------------------------------------------------------------- the runs


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """One leaf of the grid: everything a worker process or a Ray task needs (picklable)."""

    algo: str
    preset: str
    seed: int
    run_dir: str  # absolute, so a worker elsewhere writes into the same place
    steps: int
    num_envs: int
    eval_episodes: int
    scenario_set: dict[str, Any]
    algo_set: dict[str, Any]
    trainer_set: dict[str, Any]
    device: str
    cpus: int  # CPUs the run keeps busy (MA-A3C: its worker processes)

    @property
    def name(self) -> str:
        return f"{self.algo}/{self.preset}/seed{self.seed}"


@dataclasses.dataclass
class RunOutcome:
    run: str  # RunSpec.name
    status: Literal["skipped", "trained", "resumed", "failed"]
    seconds: float
    env_steps: int | None  # of the evaluated checkpoint
    error: str | None = None


def plan_runs(grid: Grid, sweep_dir: str | os.PathLike, *, device: str = "cpu") -> list[RunSpec]:
    """The runs of `grid`, every name, seed and setting validated; one ConfigError lists every problem."""
    problems = _axis_problems(grid)
    presets = _canonical_presets(grid, problems)
    per_algo: dict[str, tuple[dict[str, Any], dict[str, Any], int]] = {}
    for algo in dict.fromkeys(grid.algos):
        settings = _algo_settings(grid, algo, problems)
        if settings is not None:
            per_algo[algo] = settings
    if problems:
        raise ConfigError("the sweep grid is not valid (nothing was run):\n  " + "\n  ".join(problems))

    root = Path(sweep_dir).resolve()
    return [
        RunSpec(
            algo=algo,
            preset=preset,
            seed=seed,
            run_dir=str(root / algo / preset / f"seed{seed}"),
            steps=grid.steps,
            num_envs=grid.num_envs or algorithm_class(algo).default_num_envs,
            eval_episodes=grid.eval_episodes,
            scenario_set=dict(grid.scenario_set),
            algo_set=per_algo[algo][0],
            trainer_set=run_trainer_set(per_algo[algo][1], algo, preset, seed),
            device=device,
            cpus=per_algo[algo][2],
        )
        for algo in grid.algos
        for preset in presets
        for seed in grid.seeds
    ]


def _axis_problems(grid: Grid) -> list[str]:
    """What is wrong with the grid's axes (algorithms, presets, seeds) and its shared settings."""
    problems: list[str] = []
    if not grid.algos:
        problems.append(
            f"the grid has no algorithms; give some, e.g. --algos maddpg,samarl (allowed: {', '.join(sorted(ALGORITHMS))})"
        )
    if not grid.presets:
        problems.append(
            "the grid has no presets; give some, e.g. --presets 4v2-calm,12v4-calm (see `samarl scenarios`)"
        )
    if not grid.seeds:
        problems.append("the grid has no seeds; give at least one, e.g. --seeds 0,1,2")
    for axis in ("algos", "presets", "seeds"):
        values = getattr(grid, axis)
        repeated = sorted({str(v) for v in values if values.count(v) > 1})
        if repeated:
            problems.append(f"{axis} lists {', '.join(repeated)} more than once")
    for seed in grid.seeds:
        if not 0 <= seed < EVAL_SEED_OFFSET:
            problems.append(
                f"seed {seed} is outside 0 to {EVAL_SEED_OFFSET - 1} (larger seeds would share "
                f"worlds with the evaluation seeds)"
            )
    for name in grid.per_algo:
        if name not in ALGORITHMS:
            problems.append(f"per_algo names unknown algorithm {name!r}; allowed: {', '.join(sorted(ALGORITHMS))}")
    owned = sorted(
        set(grid.trainer_set).union(*(o.trainer_set for o in grid.per_algo.values())) & set(GRID_OWNED_TRAINER_KEYS)
    )
    if owned:
        problems.append(
            f"trainer_set may not set {', '.join(owned)}: the grid sets them (steps, num_envs, "
            f"eval_episodes, seeds, the directory layout)"
        )
    return problems


def _canonical_presets(grid: Grid, problems: list[str]) -> dict[str, str]:
    """The grid's presets, canonical name -> as given; unknown and repeated ones added to `problems`."""
    presets: dict[str, str] = {}
    for preset in grid.presets:
        try:
            canonical = resolve_config(preset, grid.scenario_set).name
        except ConfigError as exc:
            problems.append(str(exc))
            continue
        if canonical in presets:
            problems.append(f"presets {presets[canonical]!r} and {preset!r} are the same preset {canonical!r}")
        presets[canonical] = preset
    return presets


def _algo_settings(grid: Grid, algo: str, problems: list[str]) -> tuple[dict[str, Any], dict[str, Any], int] | None:
    """(algorithm settings, trainer settings, CPUs a run takes) of `algo` in the grid, validated;
    problems added to `problems`, None where the settings cannot be built at all."""
    overrides = grid.per_algo.get(algo, AlgoOverrides())
    algo_set = deep_merge(dotted_to_nested(grid.algo_set), dotted_to_nested(overrides.algo_set))
    trainer_set = {**grid.trainer_set, **overrides.trainer_set}
    try:
        cls = algorithm_class(algo)
        config = algorithm_config(algo, algo_set)
    except ConfigError as exc:
        problems.append(str(exc))
        return None
    try:
        TrainerConfig.model_validate(trainer_set)
    except ValidationError as exc:
        problems.append(format_validation_error(f"trainer settings for {algo}", exc, TrainerConfig))
        return None
    init_from = trainer_set.get("init_from")
    if init_from is not None and not hasattr(cls, "warm_start"):
        problems.append(f"init_from: {algo} cannot start from a trained policy (the on-policy algorithms can)")
    elif isinstance(init_from, str):
        try:
            init_from.format(algo=algo, preset="PRESET", seed=0)
        except (KeyError, IndexError, ValueError) as exc:
            problems.append(
                f"init_from {init_from!r} for {algo}: {exc!r}; it may name {{algo}}, {{preset}} and {{seed}}"
            )
    # train() starts an algorithm that learns from its own samples without warm-up; a
    # warm-up given for it would fail at its first step.
    on_policy = not issubclass(cls, OffPolicyAlgorithm) and not issubclass(cls, SelfCollecting)
    if on_policy and trainer_set.get("warmup_steps", 0) > 0:
        problems.append(
            f"{algo} learns on-policy and cannot start with random warm-up actions: warmup_steps="
            f"{trainer_set['warmup_steps']} must be 0 for it (give warm-up to the off-policy "
            f"algorithms only, in [per_algo.NAME.trainer_set])"
        )
    workers = getattr(config, "num_workers", None)
    cpus = 1 if workers is None else (workers or default_worker_count())
    return algo_set, trainer_set, cpus


def run_trainer_set(trainer_set: dict[str, Any], algo: str, preset: str, seed: int) -> dict[str, Any]:
    """One run's trainer settings: `init_from` may name the run to start from with {algo}, {preset}
    and {seed} (`"runs/learning/{algo}/12v4-calm/seed{seed}"`: each seed from the same seed's run)."""
    if isinstance(trainer_set.get("init_from"), str):
        return {**trainer_set, "init_from": trainer_set["init_from"].format(algo=algo, preset=preset, seed=seed)}
    return trainer_set


def completed_env_steps(run_dir: str | os.PathLike) -> int | None:
    """The checkpoint env steps its eval_final.json evaluated, or None where there is none."""
    path = Path(run_dir) / EVAL_FINAL
    if not path.exists():
        return None
    try:
        return int(read_json(path)["checkpoint_env_steps"])
    except (RunError, KeyError, TypeError, ValueError):
        return None


def is_complete(spec: RunSpec) -> bool:
    done = completed_env_steps(spec.run_dir)
    return done is not None and done >= spec.steps


def execute_run(spec: RunSpec) -> RunOutcome:
    """Train (or resume) one run, then evaluate it. Never raises: a failure is an outcome."""
    torch.set_num_threads(1)
    start = time.perf_counter()
    run_dir = Path(spec.run_dir)
    resumed = (run_dir / CHECKPOINT).exists()
    try:
        if not resumed and run_dir.exists():
            shutil.rmtree(run_dir)  # logs of a run killed before its first checkpoint
        for name in (EVAL_FINAL, TRAJECTORIES):  # an evaluation of an earlier checkpoint
            (run_dir / name).unlink(missing_ok=True)
        train(
            spec.algo,
            spec.preset,
            seed=spec.seed,
            run_dir=run_dir,
            total_env_steps=spec.steps,
            num_envs=spec.num_envs,
            eval_episodes=spec.eval_episodes,
            scenario_overrides=spec.scenario_set,
            algo_overrides=spec.algo_set,
            trainer_overrides=spec.trainer_set,
            device=spec.device,
            resume=resumed,
            progress=False,
        )
        record = evaluate_run(run_dir, episodes=spec.eval_episodes, device=spec.device, progress=False)
    except Exception:  # noqa: BLE001 - the sweep goes on and reports it
        return RunOutcome(spec.name, "failed", time.perf_counter() - start, None, traceback.format_exc())
    return RunOutcome(
        spec.name, "resumed" if resumed else "trained", time.perf_counter() - start, int(record["checkpoint_env_steps"])
    )


# ---------------------------------------------------------------------------- the local backend


def _process_context() -> Any:
    """forkserver where the platform has it (its server imports samarl once, so a run starts in
    milliseconds), else spawn; never a plain fork of a parent that may run threads."""
    if "forkserver" in mp.get_all_start_methods():
        context = mp.get_context("forkserver")
        context.set_forkserver_preload([__name__])
        return context
    return mp.get_context("spawn")


def _worker_main(spec: RunSpec, conn: Connection) -> None:
    exit_with_parent()  # a killed sweep leaves no run behind; it resumes from the checkpoints
    conn.send(execute_run(spec))
    conn.close()


def run_local(
    specs: list[RunSpec],
    report: Callable[[RunOutcome], None],
    *,
    workers: int,
    tick: Callable[[list[RunSpec]], None] | None = None,
    tick_s: float = 30.0,
) -> None:
    """Each run in a process of its own, at most `workers` CPUs busy; `report` gets each outcome,
    `tick` the runs in progress every `tick_s` seconds. A process that dies without reporting
    (killed, out of memory) is a failed run."""
    context = _process_context()
    pending = list(specs)
    running: dict[Connection, tuple[Any, RunSpec, float]] = {}
    busy = 0
    try:
        while pending or running:
            while pending and (not running or busy + min(pending[0].cpus, workers) <= workers):
                spec = pending.pop(0)
                receiver, sender = context.Pipe(duplex=False)
                process = context.Process(target=_worker_main, args=(spec, sender), name=f"sweep {spec.name}")
                process.start()
                sender.close()  # the child holds the other end: EOF here when it dies
                running[receiver] = (process, spec, time.perf_counter())
                busy += min(spec.cpus, workers)
            ready = wait(list(running), timeout=tick_s if tick is not None else None)
            if not ready and tick is not None:
                tick([spec for _, spec, _ in running.values()])
            for receiver in ready:
                process, spec, started = running.pop(receiver)
                busy -= min(spec.cpus, workers)
                try:
                    outcome = receiver.recv()
                except EOFError:
                    process.join()
                    outcome = RunOutcome(
                        spec.name,
                        "failed",
                        time.perf_counter() - started,
                        None,
                        f"the worker process ended with exit code {process.exitcode} before reporting",
                    )
                receiver.close()
                process.join()
                report(outcome)
    finally:
        for process, _, _ in running.values():  # interrupted: the runs resume from their checkpoints
            process.terminate()
            process.join()


def progress_line(spec: RunSpec) -> str:
    """One line on a run in progress, from the progress.json its trainer writes: steps done, the
    latest evaluation's accuracy, the time left at the current rate."""
    path = Path(spec.run_dir) / "progress.json"
    try:
        p = json.loads(path.read_text())
    except (OSError, ValueError):
        return f"  {spec.name}: starting"
    done, total, rate = p["env_steps"], p["total_env_steps"], p.get("env_steps_per_s")
    text = f"  {spec.name}: {done:,}/{total:,} env steps ({100 * done / max(total, 1):.0f} %)"
    latest = p.get("last_eval") or {}
    if "accuracy_mean" in latest:
        text += f", accuracy {latest['accuracy_mean']:.3f} at {latest['env_step']:,}"
    if rate:
        text += f", about {max(total - done, 0) / rate / 60:.1f} min of training left"
    return text


# ---------------------------------------------------------------------------- the sweep


@dataclasses.dataclass
class SweepResult:
    outcomes: list[RunOutcome]  # of the runs skipped or finished, in grid order

    @property
    def failed(self) -> list[RunOutcome]:
        return [o for o in self.outcomes if o.status == "failed"]


def _check_same_settings(sweep_dir: Path, grid: Grid) -> None:
    path = sweep_dir / SWEEP_JSON
    if not path.exists():
        return
    before = read_json(path)["grid"]
    now = grid.record()
    # An algorithm's own settings define only its runs: they may change while it has none here.
    ran = {p.name for p in sweep_dir.iterdir() if p.is_dir() and not p.name.startswith(("_", "."))}
    before = {**before, "per_algo": {a: v for a, v in before.get("per_algo", {}).items() if a in ran}}
    now = {**now, "per_algo": {a: v for a, v in now.get("per_algo", {}).items() if a in ran}}
    changed = [k for k in now if k not in AXES and before.get(k) != now[k]]
    if changed:
        details = "; ".join(f"{k}: {before.get(k)!r} then, {now[k]!r} now" for k in changed)
        raise ConfigError(
            f"{sweep_dir} holds a sweep with other run settings ({details}); only "
            f"{', '.join(AXES)} may change on an existing sweep directory: sweep into a new one"
        )


def _write_sweep_json(
    sweep_dir: Path, grid: Grid, backend: str, specs: list[RunSpec], outcomes: Mapping[str, RunOutcome]
) -> None:
    """The grid and every run's state. Runs of earlier invocations on the directory that this grid
    leaves out (another seed, say) keep their entries, and a skipped run keeps the wall time its
    training recorded, so the record covers the whole directory."""
    previous: dict[str, dict[str, Any]] = {}
    if (sweep_dir / SWEEP_JSON).exists():
        try:
            previous = {e["path"]: e for e in read_json(sweep_dir / SWEEP_JSON).get("runs", []) if "path" in e}
        except (RunError, AttributeError, TypeError):
            previous = {}
    runs: dict[str, dict[str, Any]] = dict(previous)
    for spec in specs:
        outcome = outcomes.get(spec.name)
        path = os.path.relpath(spec.run_dir, sweep_dir)
        seconds = (
            round(outcome.seconds, 1)
            if outcome and outcome.status != "skipped"
            else previous.get(path, {}).get("seconds")
        )
        runs[path] = {
            "algo": spec.algo,
            "preset": spec.preset,
            "seed": spec.seed,
            "path": path,
            "status": outcome.status if outcome else "pending",
            "env_steps": outcome.env_steps if outcome else None,
            "seconds": seconds,
            "error": outcome.error.strip().splitlines()[-1] if outcome and outcome.error else None,
        }
    write_json_atomic(sweep_dir / SWEEP_JSON, {"grid": grid.record(), "backend": backend, "runs": list(runs.values())})


def sweep(
    grid: Grid,
    sweep_dir: str | os.PathLike,
    *,
    backend: str = "local",
    workers: int | None = None,
    address: str | None = None,
    device: str = "cpu",
    progress: bool = True,
    log: Callable[[str], None] = tqdm.write,
) -> SweepResult:
    """Run every run of `grid` that is not complete; see the module docstring."""
    if backend not in BACKENDS:
        raise ConfigError(f"unknown backend {backend!r}; allowed: {', '.join(BACKENDS)}")
    if address is not None and backend != "ray":
        raise ConfigError(f"--address {address!r} is for the ray backend; this sweep's backend is {backend!r}")
    workers = default_worker_count() if workers is None else workers
    if workers < 1:
        raise ConfigError(f"workers must be at least 1, got {workers}")
    sweep_dir = Path(sweep_dir)
    specs = plan_runs(grid, sweep_dir, device=device)
    _check_same_settings(sweep_dir, grid)
    if backend == "ray":
        from samarl.experiments.ray_backend import require_ray

        require_ray()  # a missing extra fails before anything is written

    outcomes: dict[str, RunOutcome] = {}
    todo = []
    for spec in specs:
        if is_complete(spec):
            outcomes[spec.name] = RunOutcome(spec.name, "skipped", 0.0, completed_env_steps(spec.run_dir))
            log(f"skip {spec.name}: complete ({outcomes[spec.name].env_steps} env steps)")
        else:
            todo.append(spec)
    sweep_dir.mkdir(parents=True, exist_ok=True)
    _write_sweep_json(sweep_dir, grid, backend, specs, outcomes)
    log(f"{len(specs)} runs in {sweep_dir}: {len(specs) - len(todo)} complete, {len(todo)} to run ({backend} backend)")

    bar = tqdm(total=len(todo), unit="run", desc="sweep", disable=not progress or not todo, dynamic_ncols=True)

    def report(outcome: RunOutcome) -> None:
        outcomes[outcome.run] = outcome
        bar.update(1)
        if outcome.status == "failed":
            log(f"FAILED {outcome.run} after {outcome.seconds:.1f} s:\n{outcome.error}")
        else:
            log(f"{outcome.status} {outcome.run}: {outcome.env_steps} env steps in {outcome.seconds:.1f} s")
        _write_sweep_json(sweep_dir, grid, backend, specs, outcomes)

    try:
        if todo and backend == "local":
            run_local(
                todo,
                report,
                workers=workers,
                tick=(lambda runs: [log(progress_line(r)) for r in runs]) if progress else None,
            )
        elif todo:
            from samarl.experiments.ray_backend import run_ray

            run_ray(todo, report, address=address, workers=workers)
    finally:
        bar.close()
    result = SweepResult([outcomes[s.name] for s in specs if s.name in outcomes])
    if result.failed:
        log(f"{len(result.failed)} of {len(specs)} runs failed: {', '.join(o.run for o in result.failed)}")
    return result


__all__ = [
    "SWEEP_JSON",
    "BACKENDS",
    "Grid",
    "AlgoOverrides",
    "load_grid",
    "parse_list",
    "parse_seeds",
    "RunSpec",
    "RunOutcome",
    "plan_runs",
    "completed_env_steps",
    "is_complete",
    "execute_run",
    "run_local",
    "SweepResult",
    "sweep",
]
