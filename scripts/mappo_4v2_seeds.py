"""What MAPPO learns on 4v2-calm at the budget of its slow check, seed by seed.

For each training seed: the untrained policy (drawn first, as the check does), then 48 000
environment steps of 32 worlds; both evaluated on the same 8 episodes (seed 10 000) with their
stochastic actions, and the trained one also with its deterministic actions. Prints the return
and the formation term of each, and the trained/untrained ratio of the formation penalty that
`tests/algos/test_mappo.py::test_mappo_learns_to_keep_formation_on_4v2_calm` asserts (< 0.6).

    python scripts/mappo_4v2_seeds.py --seeds 0,1,2,3
    python scripts/mappo_4v2_seeds.py --seeds 0 --set actor_lr=1e-12   # an actor that cannot learn

About a minute per seed on one core.
"""

from __future__ import annotations

import argparse
import tempfile

import torch

import samarl
from samarl.algos.core.trainer import Trainer, TrainerConfig, evaluate_returns
from samarl.algos.registry import make_algorithm

EPISODES, EVAL_SEED = 8, 10_000


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="0,1,2,3", help="comma-separated training seeds")
    parser.add_argument("--steps", type=int, default=48_000, help="environment steps of training")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="MAPPO configuration override of the trained policy (float values)")
    args = parser.parse_args()
    torch.set_num_threads(1)  # as the tests and the trainer run
    overrides = {key: float(value) for key, value in (item.split("=", 1) for item in args.set)}
    print("| seed | untrained: return, formation | trained: return, formation | trained, deterministic: return | formation ratio |")
    print("|---:|---|---|---:|---:|")
    for seed in (int(s) for s in args.seeds.split(",")):
        env = samarl.make_env("4v2-calm", num_envs=32, seed=0, autoreset=True)
        eval_env = samarl.make_env("4v2-calm", num_envs=8, seed=EVAL_SEED, autoreset=True)
        untrained = make_algorithm("mappo", env.spec, seed=seed)
        before = evaluate_returns(eval_env, untrained, EPISODES, seed=EVAL_SEED, deterministic=False)
        algo = make_algorithm("mappo", env.spec, overrides, seed=seed)
        with tempfile.TemporaryDirectory() as run_dir:
            cfg = TrainerConfig(total_env_steps=args.steps, num_envs=env.num_envs, warmup_steps=0, eval_interval=0,
                                checkpoint_interval=0, seed=seed, run_dir=run_dir, progress=False)
            trainer = Trainer(cfg, algo, env)
            trainer.train()
            trainer.close()
        after = evaluate_returns(eval_env, algo, EPISODES, seed=EVAL_SEED, deterministic=False)
        greedy = evaluate_returns(eval_env, algo, EPISODES, seed=EVAL_SEED)
        ratio = after["return_form_mean"] / before["return_form_mean"]
        print(f"| {seed} | {before['return_mean']:.1f}, {before['return_form_mean']:.1f} "
              f"| {after['return_mean']:.1f}, {after['return_form_mean']:.1f} | {greedy['return_mean']:.1f} | {ratio:.2f} |",
              flush=True)


if __name__ == "__main__":
    main()
