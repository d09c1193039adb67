"""Where one iteration of the on-policy learning path spends its time: acting, stepping the
environment, storing the rollout, and the update, each timed around its own calls.

    python benchmarks/train_iteration.py --algo samarl --preset 4v2-calm --num-envs 1024 --iterations 3

One iteration is one rollout (`rollout_length` batched steps of B worlds, acted with the stochastic
policy and recorded) and the `update()` that learns from it: exactly the trainer's collection and
update, without its logging. Printed per iteration: seconds and share of each part. The shares are
what to compare across machines; the seconds depend on the machine and its load.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Sequence

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository root, for `benchmarks`

from benchmarks.common import set_threads  # noqa: E402

PARTS = ("act", "env", "record", "update")


def measure(
    algo_name: str,
    preset: str,
    num_envs: int,
    iterations: int,
    overrides: dict | None = None,
    scenario: dict | None = None,
) -> list[dict[str, float]]:
    """Seconds of each part, one dict per iteration."""
    import samarl
    from samarl.algos.registry import make_algorithm

    env = samarl.make_env(preset, num_envs=num_envs, seed=0, autoreset=True, overrides=scenario)
    algo = make_algorithm(algo_name, env.spec, overrides, seed=0)
    if not hasattr(algo, "rollout"):
        raise SystemExit(f"{algo_name} is not on the batched on-policy core (samarl, mappo)")
    result = env.reset(seed=0)
    rows = []
    for _ in range(iterations):
        row = dict.fromkeys(PARTS, 0.0)
        while not algo.ready():
            t0 = time.perf_counter()
            actions = algo.act(result.obs, result.state, deterministic=False)
            t1 = time.perf_counter()
            after = env.step(actions)
            t2 = time.perf_counter()
            algo.record(result, actions, after)
            row["act"] += t1 - t0
            row["env"] += t2 - t1
            row["record"] += time.perf_counter() - t2
            result = after
        t0 = time.perf_counter()
        algo.update()
        row["update"] = time.perf_counter() - t0
        rows.append(row)
    return rows


def main(argv: Sequence[str] | None = None) -> list[dict[str, float]]:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--algo", default="samarl")
    p.add_argument("--preset", default="4v2-calm")
    p.add_argument("--num-envs", type=int, default=1024)
    p.add_argument("--iterations", type=int, default=3)
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    if args.num_envs < 1 or args.iterations < 1:
        raise SystemExit("--num-envs and --iterations must be positive")
    set_threads(args.threads)
    rows = measure(args.algo, args.preset, args.num_envs, args.iterations)
    print(f"{args.algo} on {args.preset}, B = {args.num_envs}, {args.threads} thread(s): seconds (share) per iteration")
    print("| iteration | " + " | ".join(PARTS) + " | total |")
    print("|---:|" + "---:|" * (len(PARTS) + 1))
    for k, row in enumerate(rows):
        total = sum(row.values())
        print(
            f"| {k} | "
            + " | ".join(f"{row[part]:.2f} ({row[part] / total:.0%})" for part in PARTS)
            + f" | {total:.2f} |"
        )
    return rows


if __name__ == "__main__":
    main()
