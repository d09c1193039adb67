"""What `torch.compile` does for samarl's step on this machine, eager and compiled side by side.

    python benchmarks/compile_probe.py                 # the fused vehicle substep alone (about a minute)
    python benchmarks/compile_probe.py --whole-step    # TrackingEnv.step over the ideal network (minutes)
    python benchmarks/compile_probe.py --observation   # the observation builder alone, compiled whole
    python benchmarks/compile_probe.py --pieces        # the step with its whole-tracing pieces compiled in place

The substep mode captures the inputs of one execution-layer substep (`autopilot_substep` then
`auv_substep`) at 12v4-calm, B = 1024, and times that pure function eagerly and compiled
(`dynamic=False`), alternating, and prints the ratio. The whole-step mode compiles
`TrackingEnv.step` itself and reports the compile time and the time of a few compiled steps next
to eager ones. The observation mode compiles `TrackingScenario.observation` whole (`fullgraph=True`:
it traces as one graph) on the inputs of one step and times it like the substep. The pieces mode
compiles, inside the running step, the pieces named by `--compile` (`PIECES`, each traced as one
graph at the step's fixed shapes; by default the two substeps, the observation, the reward and
the global state; `tracker` adds the filter's four update functions), and times whole steps with
the pieces eager and compiled in alternating blocks.
docs/performance-history.md ("Tried and set aside: torch.compile") has the results.
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import time

import torch

import samarl
import samarl.env.scenario as scenario
import samarl.env.tracking_env as tracking_env
import samarl.execution.layer as layer
from samarl.experiments.stats import mean_ci

# Pieces of the step that `--pieces` can compile in place, as (owner, attribute); each traces as
# one graph (`fullgraph=True`) at the step's fixed shapes. Not offered: `kf_predict`, whose `out=`
# writes into non-contiguous views do not trace, and the obstacle and terrain geometry, which also
# run on data-dependent subsets (the worlds that moved, the broad phase's candidate pairs): at
# `dynamic=False` every new subset size is a new graph to compile.
PIECES = {
    "substeps": [(layer, "autopilot_substep"), (layer, "auv_substep")],
    "observation": [(scenario.TrackingScenario, "observation")],
    "reward": [(scenario, "compute_reward")],
    "global_state": [(scenario.TrackingScenario, "global_state")],
    "tracker": [
        (tracking_env, name)
        for name in ("information_form", "from_information_form", "kf_update_position", "kf_update_bearing")
    ],
}
# The default: the pieces that made the step shorter compiled (docs/performance.md).
DEFAULT_PIECES = ("substeps", "observation", "reward", "global_state")


def _env(num_envs: int, network: str | None = None):
    overrides = {"episode.max_steps": 100_000, **({"network.kind": network} if network else {})}
    env = samarl.make_env("12v4-calm", num_envs=num_envs, device="cpu", seed=0, overrides=overrides)
    env.reset(seed=0)
    gen = torch.Generator().manual_seed(0)
    actions = [torch.rand(num_envs, env.n_agents, 3, generator=gen) * 2 - 1 for _ in range(8)]
    return env, actions


def _ms_per_call(fn, calls: int) -> float:
    start = time.perf_counter()
    for _ in range(calls):
        fn()
    return (time.perf_counter() - start) / calls * 1000.0


def substep(num_envs: int, rounds: int) -> tuple[float, list[float]]:
    """The largest |compiled - eager| over the substep's outputs, and eager/compiled per round."""
    env, actions = _env(num_envs)
    captured = {}
    autopilot, vehicle = layer.autopilot_substep, layer.auv_substep

    def capture_autopilot(*args):
        captured.setdefault("autopilot", args)
        return autopilot(*args)

    def capture_vehicle(*args):
        captured.setdefault("vehicle", args)
        return vehicle(*args)

    layer.autopilot_substep, layer.auv_substep = capture_autopilot, capture_vehicle
    try:
        env.step(actions[0])
    finally:
        layer.autopilot_substep, layer.auv_substep = autopilot, vehicle

    def fused(a, v):
        drive, _, _ = autopilot(*a)
        v = list(v)
        v[3] = drive  # the vehicle substep takes the autopilot's drive
        return vehicle(*v)

    started = time.perf_counter()
    compiled = torch.compile(fused, dynamic=False)
    got = compiled(captured["autopilot"], captured["vehicle"])
    print(f"compile: {time.perf_counter() - started:.1f} s")
    want = fused(captured["autopilot"], captured["vehicle"])
    diff = _largest_difference(got, want)
    print(f"largest difference compiled - eager over the substep's outputs: {diff:.3g}")
    ratios = _alternate(
        lambda: fused(captured["autopilot"], captured["vehicle"]),
        lambda: compiled(captured["autopilot"], captured["vehicle"]),
        rounds,
        f"substep at B = {num_envs}",
    )
    return diff, ratios


def _largest_difference(got, want) -> float:
    leaves = zip(torch.utils._pytree.tree_leaves(got), torch.utils._pytree.tree_leaves(want))
    return max(float((a - b).abs().max()) for a, b in leaves)


def _alternate(eager, compiled, rounds: int, label: str, calls: int = 50) -> list[float]:
    """Time the two calls alternately, `rounds` times, and print and return eager/compiled per round."""
    ratios = []
    for _ in range(rounds):
        times = {}
        for name, call in (("eager", eager), ("compiled", compiled)):
            for _ in range(3):
                call()
            times[name] = _ms_per_call(call, calls)
        print(
            f"{label}: eager {times['eager']:.2f} ms, compiled {times['compiled']:.2f} ms, "
            f"eager/compiled {times['eager'] / times['compiled']:.2f}x"
        )
        ratios.append(times["eager"] / times["compiled"])
    return ratios


def observation(num_envs: int, rounds: int) -> tuple[float, list[float]]:
    """The same for `TrackingScenario.observation` (the local observation of every AUV, built from
    the state and one step's network output), compiled whole (`fullgraph=True`), over the ideal
    network, after 100 steps."""
    env, actions = _env(num_envs, network="ideal")
    for i in range(100):
        env.step(actions[i % len(actions)])
    captured = {}
    eager = env.scenario.observation

    def capture(env_, net):
        captured.setdefault("net", net)
        return eager(env_, net)

    env.scenario.observation = capture
    try:
        env.step(actions[0])
    finally:
        del env.scenario.observation  # back to the method
    net = captured["net"]
    started = time.perf_counter()
    compiled = torch.compile(eager, fullgraph=True, dynamic=False)
    got = compiled(env, net)
    print(f"compile: {time.perf_counter() - started:.1f} s")
    diff = _largest_difference(got, eager(env, net))
    print(f"largest difference compiled - eager over the observation: {diff:.3g}")
    return diff, _alternate(
        lambda: eager(env, net), lambda: compiled(env, net), rounds, f"observation at B = {num_envs}", 20
    )


def whole_step(num_envs: int, steps: int) -> None:
    env, actions = _env(num_envs, network="ideal")
    step = lambda i: env.step(actions[i % len(actions)])  # noqa: E731
    eager = _ms_per_call(lambda: step(0), steps)
    started = time.perf_counter()
    compiled = torch.compile(env.step, dynamic=False)
    compiled(actions[0])
    print(f"compile of TrackingEnv.step: {time.perf_counter() - started:.0f} s")
    times = []
    for i in range(steps):
        t0 = time.perf_counter()
        compiled(actions[(i + 1) % len(actions)])
        times.append(time.perf_counter() - t0)
    print(
        f"whole step at B = {num_envs}: eager {eager:.0f} ms; compiled "
        + ", ".join(f"{1000 * t:.0f}" for t in times)
        + " ms"
    )


@contextlib.contextmanager
def _switchable(pieces: list[str]):
    """Within the block, each named piece runs compiled while `switch["compiled"]` is true and
    eagerly otherwise (one `torch.compile(fullgraph=True, dynamic=False)` per function); restored on exit."""
    switch = {"compiled": False}
    saved = []

    def switched(eager, compiled):
        return lambda *a, **k: (compiled if switch["compiled"] else eager)(*a, **k)

    try:
        for piece in pieces:
            for owner, name in PIECES[piece]:
                eager = owner.__dict__[name]
                saved.append((owner, name, eager))
                setattr(owner, name, switched(eager, torch.compile(eager, fullgraph=True, dynamic=False)))
        yield switch
    finally:
        for owner, name, eager in reversed(saved):
            setattr(owner, name, eager)


def pieces_in_step(
    num_envs: int, rounds: int, pieces: list[str], skip: int = 150, block: int = 10
) -> tuple[float, list[float]]:
    """Compile time of the first compiled steps (s) and eager/compiled per round: the median step
    time of a block of `block` steps with the pieces eager over that of the next block with them
    compiled, after `skip` eager steps (ideal network, 12v4-calm)."""
    unknown = sorted(set(pieces) - set(PIECES))
    if unknown:
        raise ValueError(f"unknown pieces {unknown}; choose from {sorted(PIECES)}")
    env, actions = _env(num_envs, network="ideal")
    count = 0

    def step():
        nonlocal count
        started = time.perf_counter()
        env.step(actions[count % len(actions)])
        count += 1
        return time.perf_counter() - started

    with _switchable(pieces) as switch:
        for _ in range(skip):
            step()
        switch["compiled"] = True
        compile_s = sum(step() for _ in range(3))
        print(f"compile and the first 3 steps: {compile_s:.1f} s ({', '.join(pieces)})")
        ratios = []
        for _ in range(rounds):
            times = {}
            for compiled in (False, True):
                switch["compiled"] = compiled
                times[compiled] = statistics.median(step() for _ in range(block)) * 1000.0
            ratios.append(times[False] / times[True])
            print(
                f"step at B = {num_envs}: pieces eager {times[False]:.1f} ms, compiled {times[True]:.1f} ms, "
                f"eager/compiled {ratios[-1]:.2f}x"
            )
    ci = mean_ci(ratios)
    if ci.n > 1:
        print(f"eager/compiled over {ci.n} rounds: mean {ci.mean:.2f}x [95 %: {ci.low:.2f}, {ci.high:.2f}]")
    return compile_s, ratios


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--whole-step", action="store_true", help="compile TrackingEnv.step (minutes)")
    p.add_argument(
        "--observation",
        action="store_true",
        help="compile TrackingScenario.observation whole and time it against the eager one",
    )
    p.add_argument(
        "--pieces",
        action="store_true",
        help="compile pieces of the step in place and time whole steps, eager and compiled alternately",
    )
    p.add_argument(
        "--compile",
        default=",".join(DEFAULT_PIECES),
        help=f"pieces mode: which pieces, comma-separated, of {', '.join(PIECES)}",
    )
    p.add_argument("--num-envs", type=int, default=1024)
    p.add_argument(
        "--rounds", type=int, default=3, help="eager/compiled alternations (substep, observation and pieces modes)"
    )
    p.add_argument("--steps", type=int, default=3, help="compiled steps timed (whole-step mode)")
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    if args.whole_step:
        whole_step(args.num_envs, args.steps)
    elif args.observation:
        observation(args.num_envs, args.rounds)
    elif args.pieces:
        pieces_in_step(args.num_envs, args.rounds, [p for p in args.compile.split(",") if p])
    else:
        substep(args.num_envs, args.rounds)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
