"""The centralised critic's input, factored against concatenated: one on-policy update timed both
ways, alternating, in one process.

    python benchmarks/critic_input.py --preset 12v4-calm --num-envs 256 --rounds 2

The critics of the on-policy core read every agent's row [x, o_i, e_i] held factored
(`samarl.algos.core.agents.AgentInputs`): `MLP.forward_agents` multiplies the global state x by its
slice of the first layer once per world. The concatenated form builds the N rows (x repeated N
times) and runs the plain MLP on them, as the core did before. Both give the same values (the test
suite checks it); this prints the seconds of `update()` on the same kind of rollout each way and
their ratio per round.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Sequence

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository root, for `benchmarks`

from benchmarks.common import set_threads  # noqa: E402


def main(argv: Sequence[str] | None = None) -> list[dict[str, float]]:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--algo", default="samarl", choices=("samarl", "mappo"))
    p.add_argument("--preset", default="12v4-calm")
    p.add_argument("--num-envs", type=int, default=256)
    p.add_argument("--rollout", type=int, default=16, help="steps per rollout")
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    if min(args.num_envs, args.rollout, args.rounds, args.threads) < 1:
        raise SystemExit("--num-envs, --rollout, --rounds and --threads must be positive")
    set_threads(args.threads)
    import samarl
    from samarl.algos.core import networks
    from samarl.algos.registry import make_algorithm

    env = samarl.make_env(args.preset, num_envs=args.num_envs, seed=0, autoreset=True)
    algo = make_algorithm(args.algo, env.spec, {"rollout_length": args.rollout}, seed=0)
    result = env.reset(seed=0)
    factored = networks.MLP.forward_agents

    def concatenated(self, inputs):
        return self.net(inputs.concatenated())

    rows = []
    try:
        for _ in range(args.rounds):
            row = {}
            for name, forward in (("factored", factored), ("concatenated", concatenated)):
                networks.MLP.forward_agents = forward
                while not algo.ready():
                    actions = algo.act(result.obs, result.state, deterministic=False)
                    after = env.step(actions)
                    algo.record(result, actions, after)
                    result = after
                start = time.perf_counter()
                algo.update()
                row[name] = time.perf_counter() - start
            rows.append(row)
    finally:
        networks.MLP.forward_agents = factored
    print(f"{args.algo} on {args.preset}, B = {args.num_envs}, rollouts of {args.rollout}: seconds per update()")
    print("| round | factored | concatenated | concatenated / factored |")
    print("|---:|---:|---:|---:|")
    for k, row in enumerate(rows):
        print(
            f"| {k} | {row['factored']:.2f} | {row['concatenated']:.2f} | {row['concatenated'] / row['factored']:.2f}x |"
        )
    return rows


if __name__ == "__main__":
    main()
