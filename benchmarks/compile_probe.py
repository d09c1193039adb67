"""What `torch.compile` does for samarl's step on this machine, eager and compiled side by side.

    python benchmarks/compile_probe.py                 # the fused vehicle substep alone (about a minute)
    python benchmarks/compile_probe.py --whole-step    # TrackingEnv.step over the ideal network (minutes)
    python benchmarks/compile_probe.py --observation   # the observation builder alone, compiled whole

The substep mode captures the inputs of one execution-layer substep (`autopilot_substep` then
`auv_substep`) at 12v4-calm, B = 1024, and times that pure function eagerly and compiled
(`dynamic=False`), alternating, and prints the ratio. The whole-step mode compiles
`TrackingEnv.step` itself and reports the compile time and the time of a few compiled steps next
to eager ones. The observation mode compiles `TrackingEnv._observation` whole (`fullgraph=True`:
it traces as one graph) on the inputs of one step and times it like the substep.
docs/performance.md ("Tried and set aside: torch.compile") has the results.
"""

from __future__ import annotations

import argparse
import time

import torch

import samarl
import samarl.execution.layer as layer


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
    ratios = _alternate(lambda: fused(captured["autopilot"], captured["vehicle"]),
                        lambda: compiled(captured["autopilot"], captured["vehicle"]), rounds, f"substep at B = {num_envs}")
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
        print(f"{label}: eager {times['eager']:.2f} ms, compiled {times['compiled']:.2f} ms, "
              f"eager/compiled {times['eager'] / times['compiled']:.2f}x")
        ratios.append(times["eager"] / times["compiled"])
    return ratios


def observation(num_envs: int, rounds: int) -> tuple[float, list[float]]:
    """The same for `TrackingEnv._observation` (the local observation of every AUV, built from
    the state and one step's network output), compiled whole (`fullgraph=True`), over the ideal
    network, after 100 steps."""
    env, actions = _env(num_envs, network="ideal")
    for i in range(100):
        env.step(actions[i % len(actions)])
    captured = {}
    eager = env._observation

    def capture(net):
        captured.setdefault("net", net)
        return eager(net)

    env._observation = capture
    try:
        env.step(actions[0])
    finally:
        del env._observation  # back to the method
    net = captured["net"]
    started = time.perf_counter()
    compiled = torch.compile(eager, fullgraph=True, dynamic=False)
    got = compiled(net)
    print(f"compile: {time.perf_counter() - started:.1f} s")
    diff = _largest_difference(got, eager(net))
    print(f"largest difference compiled - eager over the observation: {diff:.3g}")
    return diff, _alternate(lambda: eager(net), lambda: compiled(net), rounds, f"observation at B = {num_envs}", 20)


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
    print(f"whole step at B = {num_envs}: eager {eager:.0f} ms; compiled "
          + ", ".join(f"{1000 * t:.0f}" for t in times) + " ms")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--whole-step", action="store_true", help="compile TrackingEnv.step (minutes)")
    p.add_argument("--observation", action="store_true",
                   help="compile TrackingEnv._observation whole and time it against the eager one")
    p.add_argument("--num-envs", type=int, default=1024)
    p.add_argument("--rounds", type=int, default=3, help="eager/compiled alternations (substep mode)")
    p.add_argument("--steps", type=int, default=3, help="compiled steps timed (whole-step mode)")
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    if args.whole_step:
        whole_step(args.num_envs, args.steps)
    elif args.observation:
        observation(args.num_envs, args.rounds)
    else:
        substep(args.num_envs, args.rounds)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
