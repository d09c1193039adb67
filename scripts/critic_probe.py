"""What MATD3's critic has learned of a tracking policy: does it rank the scripted action first?

The imitation diagnostic (`samarl.experiments.imitation`, docs/sa-marl.md) fits MATD3's actor to
the scripted controller; then the critic alone is trained on that policy's own experience (the
actor's learning rate at 0), and, after each phase below, 2,048 transitions are drawn from the
replay buffer and the critic asked, agent by agent: with every other agent on its scripted action,
is Q_i(s, scripted action of i) above Q_i(s, another action of i)? The others: the action in the
buffer (the actor's, with exploration noise), a uniform random one, zero (the command "stop"),
and the opposite of the scripted one. A critic that has learned the value of actions ranks the
scripted action above the random, zero and opposite ones in most pairs; about half means it does
not tell them apart. Also printed: the mean Q beside the mean discounted return of the same
transitions (gamma 0.99, the tracking task's setting that `samarl train` applies too; summed
forward inside the buffer's episodes, which are cut where a phase's steps end, so the sums are
short for the transitions just before; not computed with `n_step` > 1, whose rows hold n-step
sums), and how far the actor's action is from the scripted one.

    python scripts/critic_probe.py                                    # seed 0: 8,000 critic steps, then 4,000 full steps
    python scripts/critic_probe.py --critic-warmup-steps 32000
    python scripts/critic_probe.py --algo-set exploration_noise=0.3   # actions that vary more per state
    python scripts/critic_probe.py --algo-set n_step=10               # 10-step returns in the critic's targets

MATD3 only (its critic is one function of state and joint action); about 4 min on one core.
"""

from __future__ import annotations

import argparse

import torch

import samarl
from samarl.algos.core.agents import joint_actions
from samarl.env.config import parse_cli_override
from samarl.env.scripted import ScriptedController
from samarl.experiments.imitation import ImitationConfig, actor_action, build_imitator, dagger, finetune

PAIRS = 2_048


def discounted_returns(reward: torch.Tensor, done: torch.Tensor, gamma: float) -> torch.Tensor:
    """G_t = r_t + gamma G_{t+1} inside each episode, backwards over time-ordered rows: reward
    [T, ...], done [T, ...] broadcastable to it (an episode ends after row t) -> [T, ...]."""
    out = torch.zeros_like(reward)
    running = torch.zeros_like(reward[0])
    for t in range(reward.shape[0] - 1, -1, -1):
        running = reward[t] + gamma * running * (~done[t]).to(reward.dtype)
        out[t] = running
    return out


def probe(algo, expert, num_envs: int, generator: torch.Generator, cuts: list[int]) -> dict[str, float]:
    """`cuts`: buffer sizes at which a phase ended; each phase's trainer reset the worlds, so an
    episode ends there too."""
    buf = algo.buffer
    size = buf.size
    # Rows are stored a batched step at a time: row r is world r % B of step r // B (no wrap here).
    reward = buf.storage["reward"][:size].view(-1, num_envs, algo.spec.n_agents)
    done = (buf.storage["terminated"][:size] | buf.storage["truncated"][:size]).view(-1, num_envs).clone()
    for cut in cuts:
        done[cut // num_envs - 1] = True
    returns = discounted_returns(reward, done.unsqueeze(-1), algo.config.gamma).reshape(size, -1)
    if algo.config.n_step > 1:  # the rows hold n-step sums, not the one-step rewards summed here
        returns = torch.full_like(returns, float("nan"))
    idx = torch.randint(size, (PAIRS,), generator=generator)
    obs, state, taken = buf.storage["obs"][idx], buf.storage["state"][idx], buf.storage["actions"][idx]
    with torch.no_grad():
        scripted = expert(obs)
        n = scripted.shape[1]

        q_scripted = algo.q_values(algo.critic, state, joint_actions(scripted))[0]  # [PAIRS, N], member 1
        out = {"Q mean": float(q_scripted.mean()), "discounted return mean": float(returns[idx].mean()),
               "|actor - scripted|": float((actor_action(algo.actor, obs).clamp(-1, 1) - scripted).norm(dim=-1).mean())}
        others = {"buffer action": taken, "random": torch.rand(scripted.shape, generator=generator) * 2 - 1,
                  "zero": torch.zeros_like(scripted), "opposite": -scripted}
        own = torch.eye(n, dtype=torch.bool).view(n, 1, n, 1)  # variant i changes agent i's action only
        for name, other in others.items():
            # All N variants in one critic pass: [N, PAIRS, N, A] joint actions, agent i's Q of variant i.
            variants = torch.where(own, other.unsqueeze(0), scripted.unsqueeze(0)).flatten(0, 1)
            q_other = algo.q_values(algo.critic, state.repeat(n, 1), joint_actions(variants))[0].view(n, PAIRS, n)
            q_own = q_other.diagonal(dim1=0, dim2=2)  # [PAIRS, N]: agent i in variant i
            out[f"P[scripted > {name}]"] = float((q_scripted > q_own).float().mean())
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--critic-warmup-steps", type=int, default=8_000)
    parser.add_argument("--finetune-steps", type=int, default=4_000)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="scenario override for the worlds, e.g. episode.dt_s=5 (repeatable)")
    parser.add_argument("--algo-set", action="append", default=[], metavar="KEY=VALUE",
                        help="MATD3 configuration override, e.g. exploration_noise=0.5 (repeatable)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    try:
        config = ImitationConfig(critic_warmup_steps=args.critic_warmup_steps, finetune_steps=args.finetune_steps,
                                 overrides=dict(parse_cli_override(text) for text in args.set),
                                 algo_overrides=dict(parse_cli_override(text) for text in args.algo_set))
        if config.critic_warmup_steps + config.finetune_steps > 1_000_000:
            parser.error("the probe reads the replay buffer unwrapped: at most 1,000,000 steps in all")
        env = samarl.make_env(config.preset, num_envs=config.num_envs, seed=args.seed, autoreset=True,
                              overrides=config.overrides)
        algo = build_imitator("matd3", env, config, args.seed)
    except ValueError as error:  # ConfigError included
        parser.error(str(error))
    dagger(algo, env, config, args.seed)
    expert = ScriptedController.for_env(env)
    probe_generator = torch.Generator().manual_seed(1)
    print(f"MATD3, 4v2-calm, seed {args.seed}, {PAIRS} transitions from the replay buffer per probe"
          + "".join(f", {text}" for text in args.set + args.algo_set))
    cuts: list[int] = []
    for phase, steps in (("critic only", args.critic_warmup_steps), ("then all", args.finetune_steps)):
        if steps == 0:
            continue
        finetune(algo, env, ImitationConfig(critic_warmup_steps=steps) if phase == "critic only"
                 else ImitationConfig(finetune_steps=steps), seed=args.seed)
        cuts.append(algo.buffer.size)
        figures = probe(algo, expert, env.num_envs, probe_generator, cuts)
        print(f"after {steps} steps, {phase}: " + ", ".join(f"{k} {v:.3f}" for k, v in figures.items()), flush=True)


if __name__ == "__main__":
    main()
