"""Training throughput of every algorithm on samarl's tracking task: collection and updates.

    python benchmarks/train_throughput.py --quick                                 # a tiny run, seconds
    python benchmarks/train_throughput.py --markdown --json out/train_throughput.json   # the full table, minutes
    python benchmarks/train_throughput.py --from-json out/train_throughput.json --clock wall   # a saved run, again

For each preset and each algorithm of `samarl.algos.registry.ALGORITHMS`, side by side in one run:

- **collection**: B environments stepped with the algorithm's stochastic policy, one batched step
  being `act(deterministic=False)`, `env.step` and `record` (the trainer's collection without its
  episode bookkeeping), reported as transitions per second (B × steps / seconds; a transition is
  one environment's step with all its N agents). The scripted controller of `samarl.env.scripted`
  steps the same environment as the reference: its rate is the environment's own cost plus a
  cheap policy, so an algorithm's rate over it says what its policy and its storage add.
- **updates**: one `update()` as the trainer calls it.
  - Off-policy (MADDPG, MATD3, MASAC, MAAC, DSBM, SA-MARL): one update at `--batch-size`
    (default 256) from a replay buffer holding `--fill` transitions (default 2,048) that the
    algorithm's own policy collected on the same environment. The buffer's capacity is
    `--buffer-size` (default 8,192 rows) instead of the configured 10⁶, which would allocate
    gigabytes at 12v4; sampling is uniform, so its cost does not depend on the capacity.
  - MAPPO: one full update (its `ppo_epochs` over the whole rollout) of a rollout of its
    configured `rollout_length` steps of the B environments, collected untimed before each
    timed update.
  - MA-A3C learns in its worker processes while they collect, so its update cannot be timed
    apart from its collection: the run times `collect(None, steps)` with its configured workers
    (`num_workers = 0`: one per core), each stepping its own copy of the preset with B / workers
    worlds (so all workers together step B), and reports the transitions they collected per second
    and the gradient steps (one per worker segment of `n_steps`) per second.

Each measurement is a warm-up and then `--repeats` timed runs of about `--target-s` seconds
(collection runs cover whole task-allocation periods of the environment); the algorithms take
turns, the first one rotating, so a change in the machine's load falls on all of them alike.
Every run records wall-clock seconds and this process's CPU seconds; the table divides by the CPU
seconds (`--clock cpu`, the default), which leave out the time other jobs held the core, except
for MA-A3C, whose work runs in its workers and is timed by the wall clock. Reported: medians, and
ratios to a reference measured in the same run (an update's time over MADDPG's, collection over
the scripted controller's), each the median over the repeats of the ratio within one repeat.
`--from-json` prints the table of a saved run again, on either clock.
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import torch

if __package__ in (None, ""):  # run as a script: make the `benchmarks` folder importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import samarl
from benchmarks.common import (
    command_line,
    load_average,
    machine_info,
    median,
    set_threads,
    steps_for,
    time_steps,
    warm_up,
    write_json,
)
from benchmarks.train_records import (  # noqa: F401  (table, as_json: this module's interface)
    SCRIPTED,
    Case,
    Measurement,
    Result,
    Run,
    as_json,
    cases_from_json,
    contention,
    table,
)
from samarl.algos.core.base import OffPolicyAlgorithm
from samarl.algos.maa3c import default_worker_count
from samarl.algos.registry import ALGORITHMS, algorithm_class, algorithm_config, make_algorithm
from samarl.env.scripted import ScriptedController


@dataclass(frozen=True)
class Settings:
    """How each measurement is sized; `steps` / `updates` fix the timed work per run, None sizes
    it from the warm-up (about `target_s` seconds, at most `max_s`)."""

    num_envs: int = 16
    batch_size: int = 256
    buffer_size: int = 8192
    fill: int = 2048
    repeats: int = 3
    warmup: int = 3
    target_s: float = 1.0
    max_s: float = 6.0
    steps: int | None = None
    updates: int | None = None
    seed: int = 0


def timed(step: Callable[[], None], n: int) -> tuple[float, float]:
    """(wall-clock, CPU) seconds of `n` consecutive steps."""
    cpu = time.process_time()
    wall = time_steps(step, n)
    return wall, time.process_time() - cpu


class Shared:
    """The preset's environment, stepped by every collector in turn, and its current step."""

    def __init__(self, preset: str, settings: Settings) -> None:
        self.env = samarl.make_env(preset, num_envs=settings.num_envs, device="cpu", seed=settings.seed, autoreset=True)
        self.current = self.env.reset(seed=settings.seed)
        # Steps over which the environment's periodic task allocation repeats: timed collection
        # runs cover whole periods, so it counts at its true rate (as in env_throughput.py).
        self.period = max(1, round(self.env.cfg.network.allocation.period_s / self.env.dt))

    def step(self, act: Callable[[Any], torch.Tensor], record: Callable[[Any, torch.Tensor, Any], None] | None) -> None:
        before = self.current
        actions = act(before)
        after = self.env.step(actions)
        if record is not None:
            record(before, actions, after)
        self.current = after


class Trainee:
    """The scripted controller on the shared environment; the algorithms' classes below extend it.
    `prepare` readies the updates, `size_updates` warms them up and returns `update_work`, what one
    timed update run does (updates; for MA-A3C, transitions to collect)."""

    kind = "scripted"

    def __init__(self, name: str, shared: Shared) -> None:
        self.name, self.shared = name, shared
        self.result = Result(name, self.kind, Measurement(), Measurement())
        self.collect_steps = 0
        self.update_work = 0
        self.controller = ScriptedController.for_env(shared.env)

    def collect_step(self) -> None:
        """One batched step of collection."""
        self.shared.step(lambda r: self.controller(r.obs), None)

    def prepare(self, settings: Settings) -> None:
        pass

    def size_updates(self, settings: Settings) -> int:
        return 0

    def timed_updates(self, n: int) -> Run | None:
        return None

    def close(self) -> None:
        pass


class AlgorithmTrainee(Trainee):
    kind = "off-policy"

    def __init__(self, name: str, shared: Shared, algo: Any) -> None:
        super().__init__(name, shared)
        self.algo = algo

    def collect_step(self) -> None:
        algo = self.algo
        self.shared.step(lambda r: algo.act(r.obs, r.state, deterministic=False), algo.record)

    def prepare(self, settings: Settings) -> None:
        """Fill the replay buffer with `fill` transitions of the algorithm's own policy."""
        self.result.transitions_per_update = self.algo.config.batch_size
        while len(self.algo.buffer) < max(settings.fill, self.algo.config.batch_size):
            self.collect_step()

    def size_updates(self, settings: Settings) -> int:
        per_update = warm_up(self.algo.update, settings.warmup, settings.max_s)
        return settings.updates or steps_for(per_update, settings.target_s, 1, settings.max_s)

    def timed_updates(self, n: int) -> Run:
        return Run(*timed(self.algo.update, n), n, n * self.result.transitions_per_update)


class RolloutTrainee(AlgorithmTrainee):
    """MAPPO: each update learns from a fresh rollout, collected untimed before it."""

    kind = "on-policy"

    def collect_step(self) -> None:
        if self.algo.ready():  # collection alone: a full rollout is dropped, not learned from
            self.algo.rollout.clear()
        super().collect_step()

    def prepare(self, settings: Settings) -> None:
        self.result.transitions_per_update = self.algo.config.rollout_length * self.shared.env.num_envs

    def _fill(self) -> None:
        self.algo.rollout.clear()
        while not self.algo.ready():
            super().collect_step()

    def size_updates(self, settings: Settings) -> int:
        seconds = []
        for _ in range(max(1, min(settings.warmup, 2))):
            self._fill()
            seconds.append(time_steps(self.algo.update, 1))
        return settings.updates or steps_for(median(seconds), settings.target_s, 1, settings.max_s)

    def timed_updates(self, n: int) -> Run:
        wall = cpu = 0.0
        for _ in range(n):
            self._fill()
            w, c = timed(self.algo.update, 1)
            wall, cpu = wall + w, cpu + c
        return Run(wall, cpu, n, n * self.result.transitions_per_update)


class AsyncTrainee(AlgorithmTrainee):
    """MA-A3C: its workers collect and learn together; the update run times `collect`."""

    kind = "asynchronous"

    def prepare(self, settings: Settings) -> None:
        self.result.transitions_per_update = self.algo.config.n_steps * self.worlds_per_worker  # one worker's segment
        self.result.details = {"workers": self.algo.num_workers, "worlds_per_worker": self.worlds_per_worker}
        # The first call starts the worker processes (seconds); it does not count.
        self.algo.collect(None, self.segment)

    @property
    def segment(self) -> int:
        """Transitions of one segment of every worker: the least a call can ask for usefully."""
        return self.algo.config.n_steps * self.worlds_per_worker * self.algo.num_workers

    @property
    def worlds_per_worker(self) -> int:
        return max(1, self.shared.env.num_envs // self.algo.num_workers)

    def size_updates(self, settings: Settings) -> int:
        """Returns the transitions per timed call (sized from a warm-up call of 8 segments)."""
        start = time.perf_counter()
        collected = self.algo.collect(None, 8 * self.segment)
        rate = collected.env_steps / (time.perf_counter() - start)
        if settings.updates is not None:
            return settings.updates * self.segment
        return max(self.segment, int(min(settings.target_s, settings.max_s) * rate))

    def timed_updates(self, n: int) -> Run:
        start = time.perf_counter()
        collected = self.algo.collect(None, n)
        return Run(time.perf_counter() - start, None, collected.updates, collected.env_steps)

    def close(self) -> None:
        self.algo.close()


def make_trainee(name: str, preset: str, shared: Shared, settings: Settings) -> Trainee:
    if name == SCRIPTED:
        return Trainee(name, shared)
    spec, seed = shared.env.spec, settings.seed
    cls = algorithm_class(name)
    if name == "maa3c":
        config = algorithm_config(name)
        workers = config.num_workers or default_worker_count()
        worlds = max(1, settings.num_envs // workers)
        factory = functools.partial(samarl.make_env, preset, num_envs=worlds, autoreset=True)
        return AsyncTrainee(name, shared, cls(spec, config, seed=seed, env_factory=factory))
    if issubclass(cls, OffPolicyAlgorithm):
        overrides = {"batch_size": settings.batch_size, "buffer_size": settings.buffer_size}
        return AlgorithmTrainee(name, shared, make_algorithm(name, spec, overrides, seed=seed))
    return RolloutTrainee(name, shared, make_algorithm(name, spec, seed=seed))


def measure_case(preset: str, algorithms: Sequence[str], settings: Settings, log=print) -> Case:
    """Every algorithm and the scripted controller on one preset, taking turns."""
    shared = Shared(preset, settings)
    trainees = [make_trainee(name, preset, shared, settings) for name in [SCRIPTED, *algorithms]]
    try:
        for t in trainees:
            t.prepare(settings)
            per_step = warm_up(t.collect_step, settings.warmup, settings.max_s)
            t.collect_steps = settings.steps or steps_for(per_step, settings.target_s, 1, settings.max_s, shared.period)
            t.update_work = t.size_updates(settings)
        for r in range(settings.repeats):
            for t in trainees[r % len(trainees) :] + trainees[: r % len(trainees)]:  # rotate who goes first
                t.result.collect.runs.append(
                    Run(*timed(t.collect_step, t.collect_steps), t.collect_steps, t.collect_steps * shared.env.num_envs)
                )
                run = t.timed_updates(t.update_work)
                if run is not None:
                    t.result.update.runs.append(run)
            log(f"{preset}: repeat {r + 1}/{settings.repeats} done")
    finally:
        for t in trainees:
            t.close()
    return Case(preset, shared.env.n_agents, shared.env.num_envs, {t.name: t.result for t in trainees})


FULL = {
    "presets": "4v2-calm,12v4-calm",
    "algorithms": ",".join(ALGORITHMS),
    "num_envs": Settings.num_envs,
    "batch_size": Settings.batch_size,
    "fill": Settings.fill,
    "repeats": Settings.repeats,
}
QUICK = {
    "presets": "4v2-calm",
    "algorithms": ",".join(ALGORITHMS),
    "num_envs": 4,
    "batch_size": 32,
    "fill": 32,
    "repeats": 1,
    "steps": 2,
    "updates": 1,
}


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--presets", help=f"comma-separated samarl presets (default {FULL['presets']})")
    p.add_argument("--algorithms", help="comma-separated algorithms (default: all of the registry)")
    p.add_argument("--num-envs", type=int, help=f"B, environments stepped together (default {Settings.num_envs})")
    p.add_argument("--batch-size", type=int, help=f"off-policy minibatch (default {Settings.batch_size})")
    p.add_argument(
        "--buffer-size",
        type=int,
        default=Settings.buffer_size,
        help=f"off-policy replay capacity in rows (default {Settings.buffer_size})",
    )
    p.add_argument(
        "--fill", type=int, help=f"transitions in the replay buffer before updates are timed (default {Settings.fill})"
    )
    p.add_argument("--steps", type=int, help="timed collection steps per run (default: about --target-s seconds)")
    p.add_argument(
        "--updates", type=int, help="timed updates per run (MA-A3C: worker segments; default: about --target-s seconds)"
    )
    p.add_argument(
        "--repeats", type=int, help=f"timed runs per measurement, the median counts (default {Settings.repeats})"
    )
    p.add_argument("--target-s", type=float, default=Settings.target_s, help="seconds a timed run aims for")
    p.add_argument("--threads", type=int, default=1, help="torch intra-op threads (default 1, as the trainer)")
    p.add_argument(
        "--clock",
        choices=("cpu", "wall"),
        default="cpu",
        help="what the table divides by: this process's CPU seconds (default; leaves out the time other "
        "jobs held the core; MA-A3C's workers are always wall-clock) or wall-clock seconds",
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help="a tiny run: 4v2-calm, B = 4, batch 32, 2 steps and 1 update per run, one repeat",
    )
    p.add_argument("--json", metavar="PATH", help="write the runs, the command and the machine to PATH")
    p.add_argument("--markdown", action="store_true", help="print the table as markdown")
    p.add_argument("--from-json", metavar="PATH", help="instead, print the table of a run saved with --json")
    args = p.parse_args(argv)
    for name, default in (QUICK if args.quick else FULL).items():  # flags given explicitly win
        if getattr(args, name) is None:
            setattr(args, name, default)
    args.presets = [x for x in args.presets.split(",") if x]
    args.algorithms = [x for x in args.algorithms.split(",") if x and x != SCRIPTED]
    unknown = sorted(set(args.algorithms) - set(ALGORITHMS))
    if unknown:
        p.error(f"unknown algorithms {unknown}; allowed: {', '.join(ALGORITHMS)}")
    return args


def main(argv: Sequence[str] | None = None) -> list[Case]:
    args = parse_args(argv)
    if args.from_json:
        payload = json.loads(Path(args.from_json).read_text())
        cases = cases_from_json(payload)
        print(f"{payload['command']}\n{payload['machine']}\n\n{args.clock} seconds\n")
        print(table(cases, markdown=args.markdown, clock=args.clock))
        return cases
    set_threads(args.threads)
    settings = Settings(
        num_envs=args.num_envs,
        batch_size=args.batch_size,
        buffer_size=args.buffer_size,
        fill=args.fill,
        repeats=args.repeats,
        target_s=args.target_s,
        steps=args.steps,
        updates=args.updates,
    )
    machine = machine_info(packages=("samarl",))
    print(
        f"{machine['cpu']}, {machine['nproc']} cores, torch {machine['torch']}, {machine['threads']} threads, "
        f"load average {machine['load_average']}",
        flush=True,
    )
    cases = [
        measure_case(preset, args.algorithms, settings, log=lambda line: print(line, flush=True))
        for preset in args.presets
    ]
    machine["load_average_after"] = load_average()
    machine["wall_over_cpu"] = round(contention(cases), 2)
    print(
        f"\nB = {settings.num_envs}, off-policy batch {settings.batch_size}; medians of {settings.repeats}, "
        f"{args.clock} seconds (load average after: {machine['load_average_after']}; wall-clock / CPU time of "
        f"the in-process runs: {machine['wall_over_cpu']})\n"
    )
    print(table(cases, markdown=args.markdown, clock=args.clock))
    if args.json:
        write_json(args.json, as_json(cases, settings, command_line("train_throughput.py", argv), machine))
    return cases


if __name__ == "__main__":
    main()
