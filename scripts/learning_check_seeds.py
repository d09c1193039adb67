"""What MAPPO or SA-MARL learns on 4v2-calm at the budget of its slow check, seed by seed.

First the returns and collisions of standing still and of random actions on the check's
evaluation worlds. Then, for each training seed: the untrained policy (built first, as the checks do), then the check's
training budget; both evaluated on the check's evaluation worlds (one episode each), with their
stochastic and their deterministic actions. Prints the return and the formation term of each,
and the trained/untrained ratio of the stochastic policy's formation penalty, which
`tests/algos/test_mappo.py::test_mappo_learns_to_keep_formation_on_4v2_calm` asserts (< 0.6).

    python scripts/learning_check_seeds.py --algo mappo --seeds 0,1,2,3
    python scripts/learning_check_seeds.py --algo mappo --seeds 0 --set actor_lr=1e-12   # an actor that cannot learn
    python scripts/learning_check_seeds.py --algo samarl --seeds 0,1,2,3

About a minute per seed on one core.
"""

from __future__ import annotations

import argparse
import tempfile

import torch

import samarl
from samarl.algos.core.trainer import Trainer, TrainerConfig, evaluate_returns
from samarl.algos.registry import make_algorithm
from samarl.experiments.evaluate import run_episodes

# The settings of each slow check: tests/algos/test_mappo.py and tests/algos/test_samarl.py.
CHECKS = {
    "mappo": {"num_envs": 32, "steps": 48_000, "warmup": 0, "eval_worlds": 8, "eval_seed": 10_000, "algo": {}},
    "samarl": {
        "num_envs": 16,
        "steps": 12_000,
        "warmup": 2_000,
        "eval_worlds": 10,
        "eval_seed": 1_000_000,
        "algo": {"buffer_size": 12_000},
    },
}


def _evaluate(env, algo, episodes: int, seed: int) -> tuple[float, float, float]:
    """(stochastic return, deterministic return, stochastic formation term) on `episodes` episodes."""
    stochastic = evaluate_returns(env, algo, episodes, seed=seed, deterministic=False)
    greedy = evaluate_returns(env, algo, episodes, seed=seed)
    return stochastic["return_mean"], greedy["return_mean"], stochastic["return_form_mean"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algo", choices=sorted(CHECKS), default="mappo")
    parser.add_argument("--seeds", default="0,1,2,3", help="comma-separated training seeds")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="configuration override of the trained policy (float values)",
    )
    args = parser.parse_args()
    torch.set_num_threads(1)  # as the tests and the trainer run
    check = CHECKS[args.algo]
    trained_set = {**check["algo"], **{key: float(value) for key, value in (item.split("=", 1) for item in args.set)}}
    episodes, eval_seed = check["eval_worlds"], check["eval_seed"]
    print(
        f"{args.algo} on 4v2-calm, {check['steps']} environment steps of {check['num_envs']} worlds, "
        f"{episodes} evaluation episodes (seed {eval_seed})"
    )
    # The two bars of reference, on the same worlds, as test_samarl.py's check computes them.
    bare = samarl.make_env("4v2-calm", num_envs=episodes, seed=eval_seed)
    gen = torch.Generator().manual_seed(0)
    for name, policy in (
        ("standing still", lambda obs: torch.zeros(obs.shape[:-1] + (3,))),
        ("random actions", lambda obs: torch.rand(obs.shape[:-1] + (3,), generator=gen) * 2 - 1),
    ):
        metrics, _ = run_episodes(bare, policy, seed=eval_seed)
        print(
            f"{name}: return {metrics['return'].mean():.1f}, collisions per episode {metrics['collisions'].mean():.1f}"
        )
    print(
        "| seed | untrained: return stochastic, deterministic; formation (stochastic) "
        "| trained: return stochastic, deterministic; formation (stochastic) | formation ratio |"
    )
    print("|---:|---|---|---:|")
    for seed in (int(s) for s in args.seeds.split(",")):
        env = samarl.make_env("4v2-calm", num_envs=check["num_envs"], seed=0, autoreset=True)
        eval_env = samarl.make_env("4v2-calm", num_envs=episodes, seed=eval_seed, autoreset=True)
        untrained = make_algorithm(args.algo, env.spec, check["algo"], seed=seed)
        s0, d0, f0 = _evaluate(eval_env, untrained, episodes, eval_seed)
        algo = make_algorithm(args.algo, env.spec, trained_set, seed=seed)
        with tempfile.TemporaryDirectory() as run_dir:
            cfg = TrainerConfig(
                total_env_steps=check["steps"],
                num_envs=env.num_envs,
                warmup_steps=check["warmup"],
                eval_interval=0,
                checkpoint_interval=0,
                seed=seed,
                run_dir=run_dir,
                progress=False,
            )
            trainer = Trainer(cfg, algo, env)
            trainer.train()
            trainer.close()
        s1, d1, f1 = _evaluate(eval_env, algo, episodes, eval_seed)
        print(f"| {seed} | {s0:.1f}, {d0:.1f}; {f0:.1f} | {s1:.1f}, {d1:.1f}; {f1:.1f} | {f1 / f0:.2f} |", flush=True)


if __name__ == "__main__":
    main()
