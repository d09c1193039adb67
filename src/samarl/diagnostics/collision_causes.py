"""What an episode's collisions are: AUV-AUV, obstacle, seafloor or wall (the surface included),
and which way the policy drives (each action component's mean and the share of steps at its limit).

The metric `collisions` counts AUV-steps with any collision (docs/environment.md: Metrics); the
step's `info["collisions"]` holds each cause apart. This module runs a policy for one episode in
each of E worlds, as the final evaluation does, and sums every cause per episode (mean over the
worlds), and averages each component of the actions over the AUV-steps of the living AUVs, with
the share of them at the component's limit (|a| > 0.99): a policy that drives every AUV one way
whatever its target's bearing shows as a component near ±1 (docs/baselines-onpolicy.md, MA-A3C):

    python -m samarl.diagnostics.collision_causes --policy scripted --preset 48v16-calm
    python -m samarl.diagnostics.collision_causes --run RUN --preset 48v16-calm \\
        --set "episode.target_distance_m=[100,300]"

With --run, the run's trained policy acts (on another preset through the warm start's agent
mapping, `samarl eval RUN --preset`). This is a diagnostic (docs/results/README.md, "Past the
paper's scale"); nothing in training uses it.
"""

from __future__ import annotations

import argparse
from typing import Any

import torch

from samarl.env.config import parse_cli_override
from samarl.env.factory import resolve_config
from samarl.env.tracking_env import TrackingEnv
from samarl.experiments.evaluate import Policy
from samarl.experiments.files import read_run_json
from samarl.experiments.final_eval import FINAL_EVAL_SEED_OFFSET, baseline_policy, transferred_algorithm
from samarl.experiments.runs import load_policy

CAUSES = ("auv", "obstacle", "seafloor", "wall", "any")


def run_policy(run_dir: str, env: TrackingEnv) -> Policy:
    """The deterministic policy of `run_dir` for the team of `env`: its own (any algorithm), or
    another team size through the warm start (the on-policy algorithms)."""
    if read_run_json(run_dir)["env_spec"]["n_agents"] == env.spec.n_agents:
        algo, _ = load_policy(run_dir)
    else:
        algo, _ = transferred_algorithm(run_dir, env.spec)
    return lambda obs: algo.act(obs, None, deterministic=True)


SATURATED = 0.99
"""|a| above this counts as an action component at its limit."""


@torch.no_grad()
def episode_profile(env: TrackingEnv, policy: Policy, seed: int) -> tuple[dict[str, float], dict[str, list[float]]]:
    """One episode in each of the env's worlds: AUV-steps with a collision of each cause (mean over
    the worlds), and per action component its mean and the share of AUV-steps at its limit (over the
    steps of the AUVs alive when they act)."""
    result = env.reset(seed=seed)
    sums = dict.fromkeys(CAUSES, 0.0)
    action_sum = torch.zeros(env.spec.act_dim, dtype=torch.float64)
    saturated = torch.zeros(env.spec.act_dim, dtype=torch.float64)
    acting = 0.0
    for _ in range(env.cfg.episode.max_steps):
        actions = policy(result.obs).clamp(-1.0, 1.0)
        alive = env.worlds.alive.unsqueeze(-1).to(torch.float64)  # [B, N, 1]
        action_sum += (actions * alive).sum((0, 1))
        saturated += ((actions.abs() > SATURATED) * alive).sum((0, 1))
        acting += float(alive.sum())
        result = env.step(actions)
        for cause in CAUSES:
            sums[cause] += float(result.info["collisions"][cause].float().sum()) / env.num_envs
    actions = {"mean": (action_sum / acting).tolist(), "saturated": (saturated / acting).tolist()}
    return sums, actions


def collision_causes(env: TrackingEnv, policy: Policy, seed: int) -> dict[str, float]:
    """AUV-steps with a collision of each cause in one episode, mean over the env's worlds."""
    return episode_profile(env, policy, seed)[0]


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Prints both parts of `episode_profile`; returns the collision causes with the action
    statistics under "actions"."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", help="run directory whose trained policy acts")
    parser.add_argument("--policy", choices=("scripted", "random"), help="a reference controller instead")
    parser.add_argument("--preset", default="4v2-calm")
    parser.add_argument("--set", dest="overrides", action="append", metavar="KEY=VALUE", default=[])
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=FINAL_EVAL_SEED_OFFSET)
    args = parser.parse_args(argv)
    if (args.run is None) == (args.policy is None):
        parser.error("give exactly one of --run RUN and --policy scripted|random")
    torch.set_num_threads(1)
    cfg = resolve_config(args.preset, dict(parse_cli_override(text) for text in args.overrides))
    env = TrackingEnv(cfg, num_envs=args.episodes, seed=args.seed)
    policy = run_policy(args.run, env) if args.run else baseline_policy(args.policy, args.seed)(env)
    sums, actions = episode_profile(env, policy, args.seed)
    print(
        f"{args.run or args.policy} on {cfg.name} {args.overrides or ''}, {args.episodes} episodes, seed {args.seed}:"
    )
    print("  AUV-steps with a collision per episode: " + ", ".join(f"{k} {v:.1f}" for k, v in sums.items()))
    print(
        "  action components (mean, share at the limit): "
        + ", ".join(f"a{k} {m:+.3f} {s:.2f}" for k, (m, s) in enumerate(zip(actions["mean"], actions["saturated"])))
    )
    return {**sums, "actions": actions}


if __name__ == "__main__":
    main()
