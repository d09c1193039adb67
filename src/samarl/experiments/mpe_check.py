"""The validation runs of docs/baselines.md: an algorithm on PettingZoo/MPE2 `simple_spread_v3` (continuous
actions), a few seeds, the deterministic policy's final return beside a uniform random policy's.

    python -m samarl.experiments.mpe_check masac --seeds 0 1 2 --run-root runs/mpe

Every seed trains with the same budget (`--env-steps` transitions from `--num-envs` copies,
`--updates-per-step` updates per batched step after `--warmup` random steps) and is evaluated on
`--eval-episodes` episodes of copies seeded 10_000 + seed, disjoint from training. The return is
the core's: summed over the episode, averaged over agents (docs/algorithms-core.md). A JSON
summary goes to stdout and to `<run-root>/<algorithm>.json`.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from samarl.algos.core.trainer import Trainer, TrainerConfig, evaluate_returns, return_evaluator
from samarl.algos.registry import algorithm_class, make_algorithm
from samarl.env.config import parse_cli_override
from samarl.env.mpe import make_mpe_env

EVAL_SEED_OFFSET = 10_000

PAPER_SETTINGS: dict[str, dict] = {
    # MAPPO's configuration file holds the tracking task's settings (thousands of worlds); on MPE the
    # check runs the authors' simple_spread settings (marlbenchmark/on-policy, train_mpe_spread.sh and
    # config.py defaults): 10 PPO epochs of one minibatch, rollouts of 25 steps (one episode), Adam
    # 7e-4 without annealing, gradient clip 10, 64-unit ReLU layers, entropy 0.01, no observation or
    # reward normalisation (value normalisation and the clipped value loss on, as in the paper).
    "mappo": {
        "rollout_length": 25,
        "ppo_epochs": 10,
        "num_minibatches": 1,
        "entropy_coef": 0.01,
        "actor_lr": 7e-4,
        "critic_lr": 7e-4,
        "anneal_lr": False,
        "max_grad_norm": 10.0,
        "hidden": [64, 64],
        "critic_hidden": [64, 64],
        "activation": "relu",
        "normalize_observations": False,
        "normalize_rewards": False,
    },
}
"""Settings of the authors' MPE runs for algorithms whose configuration file is tuned for the tracking task."""


class UniformPolicy:
    """a ~ U[-1, 1]^A, from its own generator: the reference every learner must beat."""

    def __init__(self, act_dim: int, seed: int) -> None:
        self.act_dim, self.generator = act_dim, torch.Generator().manual_seed(seed)

    def act(self, obs: torch.Tensor, state: torch.Tensor | None, *, deterministic: bool) -> torch.Tensor:
        return torch.rand(obs.shape[:-1] + (self.act_dim,), generator=self.generator) * 2.0 - 1.0


def run_seed(
    algorithm: str,
    seed: int,
    *,
    env_steps: int = 30_000,
    num_envs: int = 8,
    warmup: int = 2_500,
    updates_per_step: float = 1.0,
    eval_interval: int = 5_000,
    eval_episodes: int = 20,
    run_root: str | Path = "runs/mpe",
    overrides: dict | None = None,
) -> dict:
    """Train one seed; its final evaluation beside the uniform policy's on the same episodes."""
    env = make_mpe_env("simple_spread_v3", num_envs=num_envs, seed=seed)
    eval_env = make_mpe_env("simple_spread_v3", num_envs=10, seed=EVAL_SEED_OFFSET + seed)
    # off-policy algorithms keep every transition; on-policy ones (MAPPO, MA-A3C) have no replay
    replay = {"buffer_size": env_steps} if "buffer_size" in algorithm_class(algorithm).config_class.model_fields else {}
    algo = make_algorithm(
        algorithm, env.spec, {**replay, **PAPER_SETTINGS.get(algorithm, {}), **(overrides or {})}, seed=seed
    )
    cfg = TrainerConfig(
        total_env_steps=env_steps,
        num_envs=num_envs,
        warmup_steps=warmup,
        updates_per_step=updates_per_step,
        eval_interval=eval_interval,
        eval_episodes=eval_episodes,
        checkpoint_interval=0,
        seed=seed,
        run_dir=str(Path(run_root) / algorithm / f"seed{seed}"),
        progress=False,
    )
    trainer = Trainer(cfg, algo, env, evaluate=return_evaluator(eval_env, EVAL_SEED_OFFSET + seed))
    summary = trainer.train()
    trainer.close()
    random_return = evaluate_returns(
        eval_env, UniformPolicy(env.spec.act_dim, seed), eval_episodes, EVAL_SEED_OFFSET + seed
    )
    return {
        "seed": seed,
        "return_mean": summary["last_eval"]["return_mean"],
        "return_std": summary["last_eval"]["return_std"],
        "random_return_mean": random_return["return_mean"],
        "updates": summary["updates"],
        "seconds": summary["seconds"],
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("algorithm")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--env-steps", type=int, default=30_000)
    p.add_argument("--num-envs", type=int, default=8)
    p.add_argument("--warmup", type=int, default=2_500)
    p.add_argument("--updates-per-step", type=float, default=1.0)
    p.add_argument("--eval-interval", type=int, default=5_000)
    p.add_argument("--eval-episodes", type=int, default=20)
    p.add_argument("--set", dest="overrides", action="append", metavar="KEY=VALUE", help="algorithm hyperparameter")
    p.add_argument("--run-root", default="runs/mpe")
    args = p.parse_args(argv)
    overrides = dict(parse_cli_override(text) for text in (args.overrides or []))
    torch.set_num_threads(1)
    started = time.time()
    protocol = {
        k: getattr(args, k)
        for k in ("env_steps", "num_envs", "warmup", "updates_per_step", "eval_interval", "eval_episodes")
    }
    runs = [
        run_seed(args.algorithm, seed, **protocol, run_root=args.run_root, overrides=overrides) for seed in args.seeds
    ]
    finals = np.array([r["return_mean"] for r in runs])
    result = {
        "algorithm": args.algorithm,
        "overrides": overrides,
        "protocol": protocol,
        "runs": runs,
        "final_return_mean_over_seeds": float(finals.mean()),
        "final_return_std_over_seeds": float(finals.std()),
        "wall_seconds": time.time() - started,
    }
    Path(args.run_root).mkdir(parents=True, exist_ok=True)
    (Path(args.run_root) / f"{args.algorithm}.json").write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
