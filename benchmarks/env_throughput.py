"""Environment throughput: agent-steps per second of samarl against VMAS and PettingZoo/MPE2.

    python benchmarks/env_throughput.py --markdown --json out/env_throughput.json
    python benchmarks/env_throughput.py --threads 1 ...   # on a machine shared with other jobs

An agent-step is one agent advanced by one policy step, so the rate is B * N * steps / seconds
and simulators with the same number of agents N compare directly. For every preset (N AUVs)
and batch size B the run measures

- samarl: `samarl.make_env(preset, num_envs=B, autoreset=True)`, actions [B, N, 3] in [-1, 1],
  over the preset's acoustic beacon network (the default), and the same again with
  `overrides={"network.kind": "ideal"}` (`samarl-ideal`): the second table gives the acoustic
  network's cost as the ratio of the two rates;
- VMAS `simple_spread` with N agents (and N landmarks), batched on the same device, actions a
  list of N tensors [B, 2] in [-1, 1];
- PettingZoo/MPE2 `simple_spread_v3` with N agents, continuous actions: one Python environment
  stepped with a dict of numpy actions. MPE has no batching; at B > 1 a user steps B of them in
  a loop, which is what is timed (only for `--mpe-batch-sizes`, as its cost is linear in B).

Each simulator runs episodes of the samarl preset's length and resets when they end, as its
users do. Actions are drawn before timing from seeded generators and cycled. Each measurement
warms up, then times a fixed number of steps (enough for about a second, fewer when a step is
slow; for samarl whole periods of its task allocation and beacon cycle where they fit, and the
same steps for both of its network kinds); the simulators of one (N, B) take turns,
`--repeats` times, and the median is reported.
`--profile` instead prints where samarl's step spends its time (benchmarks/step_profile.py).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch

if __package__ in (None, ""):  # run as a script: make the `benchmarks` folder importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import samarl
from benchmarks import step_profile
from benchmarks.common import (
    command_line,
    format_table,
    load_average,
    machine_info,
    median,
    set_threads,
    steps_for,
    time_steps,
    warm_up,
    write_json,
)

ACTION_POOL = 16  # distinct pre-drawn action sets, cycled through during timing


@dataclass(frozen=True)
class Settings:
    """How each measurement is sized. `steps` fixes the timed steps; None sizes them from the
    warm-up: `target_s` seconds, at most `max_s` where that leaves `min_steps`. The warm-up
    takes `warmup` steps, fewer when they pass `max_s`."""

    steps: int | None = None
    repeats: int = 3
    warmup: int = 3
    target_s: float = 1.0
    max_s: float = 6.0
    min_steps: int = 1
    mpe_batch_sizes: tuple[int, ...] = (1, 16)
    seed: int = 0
    # > 1: samarl also runs as a `ShardedEnv` of this many worker processes (both network kinds),
    # polling for `worker_spin_s` seconds before blocking (None: the default, `sharded.SPIN_S`).
    workers: int = 1
    worker_spin_s: float | None = None


@dataclass
class Stepper:
    """One simulator at one (N, B), ready to step with pre-drawn actions."""

    name: str
    n_agents: int
    num_envs: int
    step: Callable[[], None]
    # Steps over which the simulator's periodic work repeats; timed runs cover whole periods.
    period: int = 1
    close: Callable[[], None] = lambda: None  # frees what the simulator holds (worker processes)


@dataclass
class Measurement:
    simulator: str
    n_agents: int
    num_envs: int
    steps: int
    seconds: list[float] = field(default_factory=list)

    @property
    def rate(self) -> float:
        """Agent-steps per second, from the median run."""
        return self.num_envs * self.n_agents * self.steps / median(self.seconds)


@dataclass
class Case:
    """All simulators at one preset's N and one batch size."""

    preset: str
    n_agents: int
    num_envs: int
    measurements: dict[str, Measurement]

    def rate(self, simulator: str) -> str:
        m = self.measurements.get(simulator)
        return f"{m.rate:,.0f}" if m else "—"

    def ratio(self, simulator: str, of: str = "samarl") -> str:
        """`of`'s rate (default samarl's) over `simulator`'s."""
        m = self.measurements.get(simulator)
        if m is None or of not in self.measurements:
            return "—"
        ratio = self.measurements[of].rate / m.rate
        return f"{ratio:.2f}×" if ratio < 10 else f"{ratio:.0f}×"


def _cycle(pool: Sequence[Any], act: Callable[[Any], None]) -> Callable[[], None]:
    state = {"i": 0}

    def step() -> None:
        act(pool[state["i"] % len(pool)])
        state["i"] += 1

    return step


def action_pool(num_envs: int, n_agents: int, seed: int = 0) -> torch.Tensor:
    """samarl's pre-drawn actions, [ACTION_POOL, B, N, 3] uniform in [-1, 1], cycled while timing."""
    gen = torch.Generator().manual_seed(seed)
    return torch.rand(ACTION_POOL, num_envs, n_agents, 3, generator=gen) * 2 - 1


def samarl_stepper(
    preset: str,
    num_envs: int,
    seed: int = 0,
    network: str | None = None,
    workers: int = 1,
    worker_spin_s: float | None = None,
) -> tuple[Stepper, int]:
    """samarl's batched environment over the preset's network (`network` None: the acoustic beacon
    network every preset defaults to) or over `network.kind = network`, named `samarl-{network}`;
    with `workers` > 1 split over that many processes (`samarl.env.sharded`), named `...-w{workers}`.
    Also returns its episode length for the peers."""
    overrides = {} if network is None else {"network.kind": network}
    sharding = {"workers": workers, "worker_spin_s": worker_spin_s} if workers > 1 else {}
    env = samarl.make_env(
        preset, num_envs=num_envs, device="cpu", seed=seed, autoreset=True, overrides=overrides, **sharding
    )
    env.reset(seed=seed)
    pool = action_pool(num_envs, env.n_agents, seed)
    # Whole periods of the task allocation and of the beacon cycle (the packets of a cycle are
    # sent in a few of its steps), the same for both network kinds so they time the same steps.
    allocation = max(1, round(env.cfg.network.allocation.period_s / env.dt))
    cycle = max(1, round(env.cfg.network.schedule.cycle_s / env.dt))
    name = ("samarl" if network is None else f"samarl-{network}") + (f"-w{workers}" if workers > 1 else "")
    close = getattr(env, "close", lambda: None)
    return Stepper(
        name, env.n_agents, num_envs, _cycle(pool, env.step), math.lcm(allocation, cycle), close
    ), env.max_steps


def vmas_stepper(n_agents: int, num_envs: int, episode_steps: int, seed: int = 0) -> Stepper:
    """VMAS `simple_spread`, batched on the CPU; all episodes end together and reset together."""
    import vmas

    env = vmas.make_env(
        "simple_spread",
        num_envs=num_envs,
        device="cpu",
        continuous_actions=True,
        n_agents=n_agents,
        seed=seed,
        max_steps=episode_steps,
    )
    env.reset()
    gen = torch.Generator().manual_seed(seed)
    draws = torch.rand(ACTION_POOL, n_agents, num_envs, 2, generator=gen) * 2 - 1  # [P, N, B, 2]
    pool = [list(draw) for draw in draws]  # per step: N tensors [B, 2]

    def act(actions: list[torch.Tensor]) -> None:
        _, _, done, _ = env.step(actions)
        if done.any():
            env.reset()

    return Stepper("vmas", n_agents, num_envs, _cycle(pool, act))


def mpe_stepper(n_agents: int, num_envs: int, episode_steps: int, seed: int = 0) -> Stepper:
    """`num_envs` PettingZoo/MPE2 `simple_spread_v3` environments stepped one after the other
    (`simple_spread_v4` with mpe2 >= 1.2: the same task, see `samarl.env.mpe`)."""
    from samarl.env.mpe import simple_spread_module

    envs = [
        simple_spread_module().parallel_env(N=n_agents, max_cycles=episode_steps, continuous_actions=True)
        for _ in range(num_envs)
    ]
    for k, env in enumerate(envs):
        env.reset(seed=seed + k)
    names = list(envs[0].possible_agents)
    low = envs[0].action_space(names[0]).low  # continuous MPE actions: 5 numbers in [0, 1]
    rng = np.random.default_rng(seed)
    draws = rng.random((ACTION_POOL, num_envs, n_agents, low.shape[0]), dtype=np.float32)
    pool = [[dict(zip(names, draws[p, e])) for e in range(num_envs)] for p in range(ACTION_POOL)]

    def act(actions: list[dict[str, np.ndarray]]) -> None:
        for env, env_actions in zip(envs, actions):
            env.step(env_actions)
            if not env.agents:  # the episode ended
                env.reset()

    return Stepper("mpe2", n_agents, num_envs, _cycle(pool, act))


def measure_case(preset: str, num_envs: int, settings: Settings) -> Case:
    """Every simulator at the preset's N and batch size `num_envs`, taking turns."""
    ours, episode_steps = samarl_stepper(preset, num_envs, settings.seed)
    ideal, _ = samarl_stepper(preset, num_envs, settings.seed, network="ideal")
    steppers = [ours, ideal, vmas_stepper(ours.n_agents, num_envs, episode_steps, settings.seed)]
    if num_envs in settings.mpe_batch_sizes:
        steppers.append(mpe_stepper(ours.n_agents, num_envs, episode_steps, settings.seed))
    sharded = []
    if 1 < settings.workers <= num_envs:
        sharded = [
            samarl_stepper(preset, num_envs, settings.seed, network, settings.workers, settings.worker_spin_s)[0]
            for network in (None, "ideal")
        ]
        steppers += sharded
    try:
        return _time_case(preset, num_envs, settings, steppers, [ours, ideal] + sharded)
    finally:
        for s in steppers:
            s.close()


def _time_case(preset: str, num_envs: int, settings: Settings, steppers: list[Stepper], samarls: list[Stepper]) -> Case:
    ours = steppers[0]
    per_step = {s.name: warm_up(s.step, settings.warmup, settings.max_s) for s in steppers}
    # samarl's runs (both network kinds, in one process or several) time the same steps, sized for
    # the slowest one, so their ratios compare like with like.
    slowest = max(per_step[s.name] for s in samarls)
    per_step.update({s.name: slowest for s in samarls})
    results = {}
    for s in steppers:
        steps = settings.steps or steps_for(
            per_step[s.name], settings.target_s, settings.min_steps, settings.max_s, s.period
        )
        results[s.name] = Measurement(s.name, s.n_agents, num_envs, steps)
    for r in range(settings.repeats):
        for s in steppers[r % len(steppers) :] + steppers[: r % len(steppers)]:  # rotate who goes first
            results[s.name].seconds.append(time_steps(s.step, results[s.name].steps))
    return Case(preset, ours.n_agents, num_envs, results)


def run(presets: Sequence[str], batch_sizes: Sequence[int], settings: Settings, log=print) -> list[Case]:
    cases = []
    for preset in presets:
        for num_envs in batch_sizes:
            case = measure_case(preset, num_envs, settings)
            log(
                f"{preset:>12} B={num_envs:<5} "
                + "  ".join(
                    f"{m.simulator} {m.rate:,.0f}/s ({m.steps} steps, {median(m.seconds):.2f} s)"
                    for m in case.measurements.values()
                )
            )
            cases.append(case)
    return cases


def table(cases: Sequence[Case], markdown: bool = False) -> str:
    headers = ["agents", "B", "samarl", "VMAS", "MPE2", "samarl/VMAS", "samarl/MPE2"]
    rows = [
        [
            str(c.n_agents),
            str(c.num_envs),
            c.rate("samarl"),
            c.rate("vmas"),
            c.rate("mpe2"),
            c.ratio("vmas"),
            c.ratio("mpe2"),
        ]
        for c in cases
    ]
    return format_table(headers, rows, markdown)


def workers_table(cases: Sequence[Case], workers: int, markdown: bool = False) -> str:
    """samarl in one process and in `workers` processes, over both networks, against VMAS."""
    w = f"-w{workers}"
    headers = [
        "preset",
        "B",
        "samarl",
        f"samarl, {workers} processes",
        "ideal",
        f"ideal, {workers} processes",
        "VMAS",
        f"{workers} processes/VMAS",
        f"ideal, {workers} processes/VMAS",
    ]
    rows = [
        [
            c.preset,
            str(c.num_envs),
            c.rate("samarl"),
            c.rate("samarl" + w),
            c.rate("samarl-ideal"),
            c.rate("samarl-ideal" + w),
            c.rate("vmas"),
            c.ratio("vmas", of="samarl" + w),
            c.ratio("vmas", of="samarl-ideal" + w),
        ]
        for c in cases
        if "samarl" + w in c.measurements
    ]
    return format_table(headers, rows, markdown)


def round_ratios(case: Case, simulator: str, of: str) -> list[float]:
    """`of`'s rate over `simulator`'s in each round of the case (the runs of one round take turns
    back to back, so a slow spell of the machine that lasts a few seconds hits both)."""
    a, b = case.measurements[of], case.measurements[simulator]
    return [
        (a.num_envs * a.n_agents * a.steps / sa) / (b.num_envs * b.n_agents * b.steps / sb)
        for sa, sb in zip(a.seconds, b.seconds)
    ]


def paired_table(cases: Sequence[Case], markdown: bool = False) -> str:
    """Every samarl variant against VMAS round by round: the mean ratio with its 95 % t-interval
    over the rounds, and in how many rounds samarl was the faster."""
    from samarl.experiments.stats import mean_ci

    headers = ["preset", "B", "samarl variant", "rounds", "mean ratio to VMAS [95 % interval]", "rounds faster"]
    rows = []
    for c in cases:
        if "vmas" not in c.measurements:
            continue
        for name in c.measurements:
            if not name.startswith("samarl"):
                continue
            ratios = round_ratios(c, "vmas", of=name)
            ci = mean_ci(ratios)
            interval = f"{ci.mean:.2f}× [{ci.low:.2f}, {ci.high:.2f}]" if ci.n > 1 else f"{ci.mean:.2f}×"
            rows.append(
                [
                    c.preset,
                    str(c.num_envs),
                    name,
                    str(len(ratios)),
                    interval,
                    f"{sum(r > 1.0 for r in ratios)} of {len(ratios)}",
                ]
            )
    return format_table(headers, rows, markdown)


def network_table(cases: Sequence[Case], markdown: bool = False) -> str:
    """What the acoustic beacon network costs: samarl's rate over it against the ideal network's."""
    headers = ["preset", "B", "samarl (acoustic)", "samarl (ideal)", "acoustic/ideal"]
    rows = [
        [c.preset, str(c.num_envs), c.rate("samarl"), c.rate("samarl-ideal"), c.ratio("samarl-ideal")] for c in cases
    ]
    return format_table(headers, rows, markdown)


def as_json(cases: Sequence[Case], settings: Settings, command: str, machine: dict[str, Any]) -> dict[str, Any]:
    return {
        "command": command,
        "machine": machine,
        "settings": {**settings.__dict__, "mpe_batch_sizes": list(settings.mpe_batch_sizes)},
        "unit": "agent-steps per second: B * N * steps / seconds, median of the repeats",
        "cases": [
            {
                "preset": c.preset,
                "n_agents": c.n_agents,
                "num_envs": c.num_envs,
                **{
                    name: {
                        "steps": m.steps,
                        "seconds": m.seconds,
                        "agent_steps_per_s": m.rate,
                        **(
                            {"ratio_to_vmas_by_round": round_ratios(c, "vmas", of=name)}
                            if name.startswith("samarl") and "vmas" in c.measurements
                            else {}
                        ),
                    }
                    for name, m in c.measurements.items()
                },
            }
            for c in cases
        ],
    }


def _ints(text: str) -> tuple[int, ...]:
    return tuple(int(x) for x in text.split(",") if x)


FULL = {
    "presets": "4v2-calm,12v4-calm,48v16-calm",
    "batch_sizes": (1, 16, 256, 1024),
    "steps": None,
    "repeats": Settings.repeats,
}
QUICK = {"presets": "4v2-calm", "batch_sizes": (1, 16), "steps": 5, "repeats": 1}


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--presets", help=f"comma-separated samarl presets (default {FULL['presets']})")
    p.add_argument("--batch-sizes", type=_ints, help="comma-separated B (default 1,16,256,1024)")
    p.add_argument(
        "--mpe-batch-sizes",
        type=_ints,
        default=Settings.mpe_batch_sizes,
        help="the B at which MPE2 is looped over B environments (default 1,16; its cost is linear in B)",
    )
    p.add_argument("--steps", type=int, help="timed steps per measurement (default: about 1 s each, at most 6 s)")
    p.add_argument(
        "--repeats", type=int, help=f"timed runs per measurement, the median counts (default {Settings.repeats})"
    )
    p.add_argument(
        "--threads",
        type=int,
        default=os.cpu_count(),
        help="torch intra-op threads (default: the machine's cores; 1 on a machine shared with other jobs)",
    )
    p.add_argument("--quick", action="store_true", help="a tiny run: 4v2-calm, B in {1, 16}, 5 steps, one repeat")
    p.add_argument("--json", metavar="PATH", help="write the measurements, the command and the machine to PATH")
    p.add_argument("--markdown", action="store_true", help="print the table as markdown")
    p.add_argument(
        "--workers",
        type=int,
        default=1,
        help="> 1: also time samarl as one batch in this many processes (make_env(workers=W): the "
        "caller and W - 1 workers), over both networks, at every B >= W",
    )
    p.add_argument(
        "--worker-spin",
        type=float,
        metavar="S",
        help="with --workers: seconds a process polls its pipe before it blocks (default 0.02; 0 blocks at once)",
    )
    p.add_argument(
        "--profile",
        action="store_true",
        help="instead, profile samarl's step at the first preset and the largest batch size "
        "(--steps steps, default 20: one task-allocation period)",
    )
    p.add_argument(
        "--network",
        choices=("acoustic", "ideal"),
        default="acoustic",
        help="with --profile: the network the profiled step runs over (default acoustic, the presets' own)",
    )
    p.add_argument(
        "--profile-from",
        type=int,
        default=3,
        metavar="STEP",
        help="with --profile: the steps taken before profiling (default 3, a warm-up; later steps of "
        "an episode have more collisions under the random actions, see benchmarks/contact_load.py)",
    )
    args = p.parse_args(argv)
    if args.workers < 1:
        p.error(f"--workers must be at least 1, got {args.workers}")
    if args.worker_spin is not None and (args.workers < 2 or args.worker_spin < 0):
        p.error(f"--worker-spin {args.worker_spin}: needs --workers of 2 or more and 0 seconds or more")
    for name, default in (QUICK if args.quick else FULL).items():  # flags given explicitly win
        if getattr(args, name) is None:
            setattr(args, name, default)
    args.presets = [x for x in args.presets.split(",") if x]
    return args


def main(argv: Sequence[str] | None = None) -> list[Case]:
    args = parse_args(argv)
    set_threads(args.threads)
    if args.profile:
        network = None if args.network == "acoustic" else args.network
        print(
            step_profile.profile(
                args.presets[0], max(args.batch_sizes), args.steps or 20, network=network, start=args.profile_from
            )
        )
        return []
    machine = machine_info(packages=("samarl", "vmas", "mpe2", "pettingzoo"))
    settings = Settings(
        steps=args.steps,
        repeats=args.repeats,
        mpe_batch_sizes=args.mpe_batch_sizes,
        workers=args.workers,
        worker_spin_s=args.worker_spin,
    )
    print(
        f"{machine['cpu']}, {machine['nproc']} cores, torch {machine['torch']}, {machine['threads']} threads, "
        f"load average {machine['load_average']}",
        flush=True,
    )
    cases = run(args.presets, args.batch_sizes, settings, log=lambda line: print(line, flush=True))
    machine["load_average_after"] = load_average()
    print(
        f"\nagent-steps per second, median of {settings.repeats} "
        f"(load average after: {machine['load_average_after']})\n"
    )
    print(table(cases, markdown=args.markdown))
    print("\nThe acoustic beacon network's cost: samarl over it (the presets' default) against the ideal network\n")
    print(network_table(cases, markdown=args.markdown))
    if args.workers > 1:
        print(f"\nsamarl in {args.workers} processes (make_env(..., workers={args.workers})) against one process\n")
        print(workers_table(cases, args.workers, markdown=args.markdown))
    print("\nEvery samarl variant against VMAS, round by round (the simulators take turns in each round)\n")
    print(paired_table(cases, markdown=args.markdown))
    if args.json:
        write_json(args.json, as_json(cases, settings, command_line("env_throughput.py", argv), machine))
    return cases


if __name__ == "__main__":
    main()
