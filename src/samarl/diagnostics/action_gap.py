"""The action gap of a tracking task, measured by rollouts: how much is one command worth?

A critic that is to tell a good action from a bad one must resolve the difference of their values,
Q(s, a_good) - Q(s, a_bad) (the action gap, Farahmand 2011; Bellemare et al. 2016), against the
size of the values themselves. This module measures that difference for the scripted controller
(`samarl.env.scripted`), without any learned network, by rolling the worlds out twice from the same
state:

- the worlds are driven by the scripted controller for `start_step` steps, and their whole state,
  random generator included, is saved (`TrackingEnv.state_dict`);
- from that state, agent i takes a *variant* action for `hold` steps while the others follow the
  scripted controller, then everybody follows it until `horizon` steps have passed;
- the same worlds, restored from the same state, are rolled out with agent i on its scripted
  action throughout. The generator's draws (currents, sonar, noise) are the same in both rollouts:
  common random numbers, so the difference is the action's doing and not the noise's.

The difference of agent i's discounted return (gamma as in training, 0.99), G(scripted) - G(variant),
is a sample of Q(s, scripted) - Q(s, variant) under the scripted policy, truncated at the horizon
(gamma^horizon of the tail is dropped, the same tail in both rollouts). The variants are those of
`samarl.diagnostics.critic_probe`: a uniform random action, zero (the command "stop") and the opposite of
the scripted one.

    python -m samarl.diagnostics.action_gap                       # 4v2-calm, hold 1, 5 and 20 steps
    python -m samarl.diagnostics.action_gap --preset 12v4-calm --seeds 0,1,2

This is a diagnostic (docs/sa-marl-offpolicy.md, "Why the critic cannot rank"); nothing in training uses it.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from typing import Callable, Sequence

import torch

import samarl
from samarl.env.config import parse_cli_override
from samarl.env.scripted import ScriptedController
from samarl.experiments.runs import write_json_atomic
from samarl.experiments.stats import mean_ci

VARIANTS = ("random", "zero", "opposite")


@dataclass(frozen=True)
class GapConfig:
    preset: str = "4v2-calm"
    num_envs: int = 32
    start_step: int = 100
    horizon: int = 250
    holds: tuple[int, ...] = (1, 5, 20)
    gamma: float = 0.99

    def __post_init__(self) -> None:
        if self.num_envs < 2:
            raise ValueError(f"num_envs={self.num_envs}: at least 2 worlds, for an interval over them")
        if self.start_step < 0:
            raise ValueError(f"start_step={self.start_step} must be at least 0")
        if not self.holds or any(h < 1 for h in self.holds):
            raise ValueError(f"holds={self.holds}: one or more step counts, each at least 1")
        if self.horizon < max(self.holds):
            raise ValueError(f"horizon={self.horizon} must be at least the longest hold ({max(self.holds)})")
        if not 0.0 < self.gamma <= 1.0:
            raise ValueError(f"gamma={self.gamma} must lie in (0, 1]")


def variant_action(name: str, scripted: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """The variant `name` of the scripted actions [B, N, A], same shape, in [-1, 1]."""
    if name == "random":
        return torch.rand(scripted.shape, generator=generator, dtype=scripted.dtype) * 2 - 1
    if name == "zero":
        return torch.zeros_like(scripted)
    if name == "opposite":
        return -scripted
    raise ValueError(f"unknown variant {name!r}; known: {', '.join(VARIANTS)}")


def rollout_return(
    env,
    policy: Callable[[torch.Tensor], torch.Tensor],
    obs: torch.Tensor,
    steps: int,
    gamma: float,
    deviate: Callable[[int, torch.Tensor], torch.Tensor] | None = None,
) -> torch.Tensor:
    """Every agent's discounted return [B, N] over `steps` steps from the env's current state, whose
    observation is `obs`; `deviate(t, actions)` may change the policy's actions at step t."""
    total = torch.zeros(obs.shape[:2])
    running = torch.ones(obs.shape[0], dtype=torch.bool)  # [B]: not terminated yet
    discount = 1.0
    for t in range(steps):
        actions = policy(obs)
        if deviate is not None:
            actions = deviate(t, actions)
        result = env.step(actions)
        if bool(result.truncated.any()):
            raise ValueError(
                f"an episode reached its step limit {t + 1} steps into the rollout: "
                "start earlier or shorten the horizon"
            )
        total += discount * result.reward.cpu() * running[:, None]
        running &= ~result.terminated.cpu()  # a terminated world (a collision) earns nothing more
        discount *= gamma
        obs = result.obs
    return total


def measure(config: GapConfig, seed: int, overrides: dict | None = None) -> dict[str, torch.Tensor]:
    """One seed's worlds: {"scripted": agent i's return G [B, N] on the scripted actions} and, for
    every variant and hold, {f"{variant}, hold {h}": G(scripted) - G(variant) [B, N]}, where entry
    [b, i] is agent i's variant in world b (the other agents scripted)."""
    env = samarl.make_env(config.preset, num_envs=config.num_envs, seed=seed, autoreset=False, overrides=overrides)
    limit = env.cfg.episode.max_steps
    if config.start_step + config.horizon >= limit:
        raise ValueError(
            f"start_step + horizon = {config.start_step + config.horizon} must stay below the "
            f"episode's {limit} steps (the rollouts must not reach its end)"
        )
    policy = ScriptedController.for_env(env)
    obs = env.reset(seed=seed).obs
    for _ in range(config.start_step):
        obs = env.step(policy(obs)).obs
    saved = env.state_dict()

    def restored() -> torch.Tensor:
        env.load_state_dict(saved)
        return obs

    base = rollout_return(env, policy, restored(), config.horizon, config.gamma)  # [B, N]
    out = {"scripted": base}
    noise = torch.Generator().manual_seed(seed)
    for hold in config.holds:
        for name in VARIANTS:
            gap = torch.empty_like(base)
            # One rollout per agent, not one batch of N copies of the worlds: the generator's draws
            # for a batch of N*B worlds differ from those for B, so the copies would not share the
            # scripted rollout's random numbers (only the restored state of these B worlds does).
            for agent in range(env.n_agents):

                def deviate(t: int, actions: torch.Tensor, agent=agent, hold=hold, name=name) -> torch.Tensor:
                    if t >= hold:
                        return actions
                    actions = actions.clone()
                    actions[:, agent] = variant_action(name, actions[:, agent], noise)
                    return actions

                other = rollout_return(env, policy, restored(), config.horizon, config.gamma, deviate)
                gap[:, agent] = base[:, agent] - other[:, agent]
            out[f"{name}, hold {hold}"] = gap
    return out


def summarise(per_seed: Sequence[dict[str, torch.Tensor]]) -> dict[str, dict[str, float]]:
    """Figures pooled over seeds. The unit of the 95 % interval is a world (its agents' mean gap):
    the agents of one world share its state and are not independent samples."""
    pooled = {key: torch.cat([figures[key] for figures in per_seed]) for key in per_seed[0]}  # [seeds * B, N]
    q = pooled.pop("scripted")
    out = {"scripted": {"Q mean": float(q.mean()), "Q std over worlds": float(q.mean(dim=1).std())}}
    for key, gap in pooled.items():
        summary = mean_ci(gap.mean(dim=1).numpy())
        out[key] = {
            "gap mean": summary.mean,
            "gap low": summary.low,
            "gap high": summary.high,
            "gap / |Q|": summary.mean / abs(float(q.mean())),
            "P[scripted > variant]": float((gap > 0).float().mean()),
        }
    return out


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m samarl.diagnostics.action_gap", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--preset", default=GapConfig.preset)
    parser.add_argument("--seeds", default="0", help="comma-separated world seeds, e.g. 0,1,2")
    parser.add_argument("--num-envs", type=int, default=GapConfig.num_envs)
    parser.add_argument("--start-step", type=int, default=GapConfig.start_step)
    parser.add_argument("--horizon", type=int, default=GapConfig.horizon)
    parser.add_argument("--holds", default=",".join(map(str, GapConfig.holds)), help="comma-separated step counts")
    parser.add_argument("--gamma", type=float, default=GapConfig.gamma, help="discount of the returns compared")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="environment override")
    parser.add_argument("--json", default=None, help="also write the figures to this file")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    try:
        seeds = [int(s) for s in args.seeds.split(",")]
        holds = tuple(int(h) for h in args.holds.split(","))
        config = GapConfig(
            preset=args.preset,
            num_envs=args.num_envs,
            start_step=args.start_step,
            horizon=args.horizon,
            holds=holds,
            gamma=args.gamma,
        )
        overrides = dict(parse_cli_override(text) for text in args.set)
        samarl.make_env(
            config.preset, num_envs=1, overrides=overrides
        )  # a bad preset or override fails here, before work
    except ValueError as error:  # ConfigError included
        parser.error(str(error))
    per_seed = []
    for seed in seeds:
        try:
            per_seed.append(measure(config, seed, overrides))
        except ValueError as error:
            parser.error(str(error))
    figures = summarise(per_seed)
    print(
        f"{config.preset}, {config.num_envs} worlds x {len(seeds)} seed(s), from step {config.start_step}, "
        f"horizon {config.horizon}, gamma {config.gamma}" + (f", {', '.join(args.set)}" if args.set else "")
    )
    for key, row in figures.items():
        print(f"  {key}: " + ", ".join(f"{name} {value:.4f}" for name, value in row.items()))
    if args.json:
        write_json_atomic(
            args.json,
            {
                "config": vars(args),
                "figures": figures,
                "per_seed": {seed: {k: v.tolist() for k, v in raw.items()} for seed, raw in zip(seeds, per_seed)},
            },
        )


if __name__ == "__main__":
    main()
