"""What MATD3's critic has learned of a tracking policy: does it rank the scripted action first?

The imitation diagnostic (`samarl.diagnostics.imitation`, docs/sa-marl-offpolicy.md) fits MATD3's actor to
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

    python -m samarl.diagnostics.critic_probe                                    # seed 0: 8,000 critic steps, then 4,000 full steps
    python -m samarl.diagnostics.critic_probe --critic-warmup-steps 32000
    python -m samarl.diagnostics.critic_probe --algo-set exploration_noise=0.3   # actions that vary more per state
    python -m samarl.diagnostics.critic_probe --algo-set n_step=10               # 10-step returns in the critic's targets
    python -m samarl.diagnostics.critic_probe --critic-warmup-steps 32000 --fit-returns 30   # and a critic fitted to returns

With `--fit-returns EPOCHS`, a fresh critic of the same architecture is also regressed, after the
critic phase, on the Monte-Carlo returns of the buffer's rows that have 300 steps of their episode
after them (or whose episode terminated), and asked the same question: what this architecture can
rank when its target is the return itself rather than a bootstrapped one.

MATD3 only (its critic is one function of state and joint action); about 4 min on one core.
"""

from __future__ import annotations

import argparse

import torch
from torch import nn

import samarl
from samarl.algos.core.agents import append_agent_id, centralised_critic_input, joint_actions
from samarl.algos.core.networks import EnsembleMLP
from samarl.algos.core.returns import gae
from samarl.algos.core.seeding import seeded_init
from samarl.env.config import parse_cli_override
from samarl.env.scripted import ScriptedController
from samarl.diagnostics.imitation import ImitationConfig, actor_action, build_imitator, dagger, finetune

PAIRS = 2_048
RETURN_HORIZON = 300  # gamma^300 = 0.05 of a complete row's return is missing at 0.99


def discounted_returns(reward: torch.Tensor, done: torch.Tensor, gamma: float) -> torch.Tensor:
    """G_t = r_t + gamma G_{t+1} inside each episode, backwards over time-ordered rows: reward
    [T, B, *agents], done [T, B] (an episode ends after row t) -> [T, B, *agents]. The package's
    GAE with lambda = 1 and no values (`samarl.algos.core.returns.gae`, as MA-A3C's n-step
    returns use it), every episode end counted as a truncation."""
    zeros = torch.zeros_like(reward)
    return gae(reward, zeros, zeros, torch.zeros_like(done), done, gamma, lam=1.0)[0]


def buffer_returns(algo, num_envs: int, cuts: list[int], horizon: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Every row's discounted return [size, N] and whether it is complete [size]: its episode
    terminated, or at least `horizon` steps of it follow the row (gamma^horizon of the tail is
    missing then). `cuts`: buffer sizes at which a phase ended; each phase's trainer reset the
    worlds, so an episode ends there too (cut short, as a truncation is)."""
    buf = algo.buffer
    size = buf.size
    # Rows are stored a batched step at a time: row r is world r % B of step r // B (no wrap here).
    reward = buf.storage["reward"][:size].view(-1, num_envs, algo.spec.n_agents)
    terminated = buf.storage["terminated"][:size].view(-1, num_envs)
    done = (terminated | buf.storage["truncated"][:size].view(-1, num_envs)).clone()
    for cut in cuts:
        done[cut // num_envs - 1] = True
    done[-1] = True  # the collected steps end there too
    returns = discounted_returns(reward, done, algo.config.gamma).reshape(size, -1)
    follow = torch.zeros_like(terminated, dtype=torch.long)  # [T, B]: steps of the episode from this row on
    ends_terminated = torch.zeros_like(terminated)  # [T, B]: that episode ended in a termination
    for t in range(done.shape[0] - 1, -1, -1):
        if t == done.shape[0] - 1:
            follow[t], ends_terminated[t] = 1, terminated[t]
            continue
        follow[t] = torch.where(done[t], 1, follow[t + 1] + 1)
        ends_terminated[t] = torch.where(done[t], terminated[t], ends_terminated[t + 1])
    complete = (ends_terminated | (follow >= horizon)).reshape(size)
    if algo.config.n_step > 1:  # the rows hold n-step sums, not the one-step rewards summed here
        returns, complete = torch.full_like(returns, float("nan")), torch.zeros_like(complete)
    return returns, complete


def rank(q, expert, obs, state, taken, generator: torch.Generator) -> dict[str, float]:
    """Whether the critic `q(state [b, S], joint [b, N, N*A]) -> [b, N]` values agent i's scripted
    action above other ones, the others scripted."""
    with torch.no_grad():
        scripted = expert(obs)
        n = scripted.shape[1]
        pairs = obs.shape[0]
        q_scripted = q(state, joint_actions(scripted))  # [pairs, N]
        out = {"Q mean": float(q_scripted.mean())}
        others = {
            "buffer action": taken,
            "random": torch.rand(scripted.shape, generator=generator) * 2 - 1,
            "zero": torch.zeros_like(scripted),
            "opposite": -scripted,
        }
        own = torch.eye(n, dtype=torch.bool).view(n, 1, n, 1)  # variant i changes agent i's action only
        for name, other in others.items():
            # All N variants in one critic pass: [N, pairs, N, A] joint actions, agent i's Q of variant i.
            variants = torch.where(own, other.unsqueeze(0), scripted.unsqueeze(0)).flatten(0, 1)
            q_other = q(state.repeat(n, 1), joint_actions(variants)).view(n, pairs, n)
            q_own = q_other.diagonal(dim1=0, dim2=2)  # [pairs, N]: agent i in variant i
            out[f"P[scripted > {name}]"] = float((q_scripted > q_own).float().mean())
    return out


def probe(algo, expert, num_envs: int, generator: torch.Generator, cuts: list[int]) -> dict[str, float]:
    """The algorithm's own critic, asked about PAIRS rows of its buffer."""
    returns, _ = buffer_returns(algo, num_envs, cuts, horizon=1)
    buf = algo.buffer
    idx = torch.randint(buf.size, (PAIRS,), generator=generator)
    obs, state, taken = buf.storage["obs"][idx], buf.storage["state"][idx], buf.storage["actions"][idx]
    figures = rank(lambda x, joint: algo.q_values(algo.critic, x, joint)[0], expert, obs, state, taken, generator)
    with torch.no_grad():
        off = (actor_action(algo.actor, obs).clamp(-1, 1) - expert(obs)).norm(dim=-1).mean()
    return {
        "Q mean": figures.pop("Q mean"),
        "discounted return mean": float(returns[idx].mean()),
        "|actor - scripted|": float(off),
        **figures,
    }


class AdvantageCritic(nn.Module):
    """Q_i(s, a) = V_i(s) + A_i(s, a) - A_i(s, mu(s)): the state's value and the action's advantage
    in two networks, the advantage zero at the policy's action (dueling networks, Wang et al. 2016;
    advantage updating, Baird 1994, and its continuous-time form, Tallec, Blier and Ollivier 2019).
    Each network is as wide as MATD3's critic; inputs as its critic's, V without the actions."""

    def __init__(self, spec, hidden) -> None:
        super().__init__()
        n, s, a = spec.n_agents, spec.state_dim, spec.act_dim
        self.value = EnsembleMLP(1, s + n, 1, hidden)
        self.advantage = EnsembleMLP(1, s + n * a + n, 1, hidden)

    def v(self, state: torch.Tensor, n: int) -> torch.Tensor:
        return self.value.forward_shared(append_agent_id(state[:, None, :].expand(-1, n, -1)))[0].squeeze(-1)

    def a(self, state: torch.Tensor, joint: torch.Tensor) -> torch.Tensor:
        return self.advantage.forward_shared(centralised_critic_input(state, joint))[0].squeeze(-1)

    def forward(self, state: torch.Tensor, joint: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
        """state [b, S], joint and reference (the policy's joint action) [b, N, N*A] -> Q [b, N]."""
        return self.v(state, joint.shape[1]) + self.a(state, joint) - self.a(state, reference)


def fit_to_returns(
    algo,
    fresh,
    expert,
    num_envs: int,
    cuts: list[int],
    epochs: int,
    generator: torch.Generator,
    form: str = "plain",
    horizon: int = RETURN_HORIZON,
) -> dict[str, float]:
    """A fresh critic regressed on the complete rows' Monte-Carlo returns (`horizon` steps)
    instead of TD targets, for `epochs` passes (Adam, the algorithm's critic learning rate, batch
    1024); 10 % of the rows held out. Then asked, on held-out rows, what the TD-trained critic was
    asked. `form` "plain": MATD3's critic architecture (`fresh.critic`, another initialisation);
    "advantage": `AdvantageCritic`, its reference the imitating actor's deterministic action."""
    returns, complete = buffer_returns(algo, num_envs, cuts, horizon)
    rows = torch.nonzero(complete).squeeze(-1)
    if rows.numel() < 100:
        raise ValueError(
            f"{rows.numel()} rows have {horizon} steps of their episode after them: "
            "collect more critic steps (--critic-warmup-steps)"
        )
    rows = rows[torch.randperm(rows.numel(), generator=generator)]
    held, train = rows[: rows.numel() // 10], rows[rows.numel() // 10 :]
    storage = algo.buffer.storage
    if form == "plain":
        critic = fresh.critic

        def q(state: torch.Tensor, joint: torch.Tensor) -> torch.Tensor:
            return algo.q_values(critic, state, joint)[0]

        def q_of(index: torch.Tensor) -> torch.Tensor:
            return q(storage["state"][index], joint_actions(storage["actions"][index]))
    elif form == "advantage":
        with seeded_init(fresh.init_seed):
            critic = AdvantageCritic(algo.spec, algo.config.hidden)

        def q(state: torch.Tensor, joint: torch.Tensor) -> torch.Tensor:  # up to the reference term, equal per state
            return critic.v(state, joint.shape[1]) + critic.a(state, joint)

        with torch.no_grad():  # the actor is fixed here: its joint action once per row, not per epoch
            reference = joint_actions(actor_action(algo.actor, storage["obs"][: algo.buffer.size]))

        def q_of(index: torch.Tensor) -> torch.Tensor:
            return critic(storage["state"][index], joint_actions(storage["actions"][index]), reference[index])
    else:
        raise ValueError(f"unknown critic form {form!r}; known: plain, advantage")
    optim = torch.optim.Adam(critic.parameters(), lr=algo.config.critic_lr)

    for _ in range(epochs):
        for batch in train[torch.randperm(train.numel(), generator=generator)].split(1024):
            loss = ((q_of(batch) - returns[batch]) ** 2).mean()
            optim.zero_grad()
            loss.backward()
            optim.step()
    with torch.no_grad():
        residual = float(((q_of(held) - returns[held]) ** 2).mean())
        r2 = 1.0 - residual / float(returns[held].var())
        rms = residual**0.5
    pick = held[torch.randint(held.numel(), (min(PAIRS, held.numel()),), generator=generator)]
    figures = rank(q, expert, storage["obs"][pick], storage["state"][pick], storage["actions"][pick], generator)
    with torch.no_grad():
        figures["Q mean"] = float(q_of(pick).mean())  # the buffer's actions, the reference term included
    return {
        "rows": float(rows.numel()),
        "held-out R^2": r2,
        "held-out RMS error": rms,
        "return mean": float(returns[pick].mean()),
        **figures,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--critic-warmup-steps", type=int, default=8_000)
    parser.add_argument("--finetune-steps", type=int, default=4_000)
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="scenario override for the worlds, e.g. episode.dt_s=5 (repeatable)",
    )
    parser.add_argument("--updates-per-step", type=float, default=1.0, help="critic updates per batched step")
    parser.add_argument(
        "--fit-returns",
        type=int,
        default=0,
        metavar="EPOCHS",
        help="also regress a fresh critic on the Monte-Carlo returns after the critic phase",
    )
    parser.add_argument(
        "--return-horizon",
        type=int,
        default=RETURN_HORIZON,
        help="steps of its episode a row needs after it to count as complete for the fit",
    )
    parser.add_argument(
        "--fit-form",
        action="append",
        choices=("plain", "advantage"),
        default=None,
        help="the fitted critic's form (repeatable; default plain): MATD3's, or V(s) + A(s, a) - A(s, mu(s))",
    )
    parser.add_argument(
        "--algo-set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="MATD3 configuration override, e.g. exploration_noise=0.5 (repeatable)",
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    try:
        config = ImitationConfig(
            critic_warmup_steps=args.critic_warmup_steps,
            finetune_steps=args.finetune_steps,
            updates_per_step=args.updates_per_step,
            overrides=dict(parse_cli_override(text) for text in args.set),
            algo_overrides=dict(parse_cli_override(text) for text in args.algo_set),
        )
        if config.critic_warmup_steps + config.finetune_steps > 1_000_000:
            parser.error("the probe reads the replay buffer unwrapped: at most 1,000,000 steps in all")
        env = samarl.make_env(
            config.preset, num_envs=config.num_envs, seed=args.seed, autoreset=True, overrides=config.overrides
        )
        algo = build_imitator("matd3", env, config, args.seed)
    except ValueError as error:  # ConfigError included
        parser.error(str(error))
    if args.fit_returns and algo.config.n_step > 1:
        parser.error("--fit-returns sums the one-step rewards of the buffer: it needs n_step = 1")
    if args.fit_returns < 0 or args.return_horizon < 1:
        parser.error(
            f"--fit-returns {args.fit_returns} must be at least 0, --return-horizon {args.return_horizon} at least 1"
        )
    dagger(algo, env, config, args.seed)
    expert = ScriptedController.for_env(env)
    probe_generator = torch.Generator().manual_seed(1)
    print(
        f"MATD3, 4v2-calm, seed {args.seed}, {PAIRS} transitions from the replay buffer per probe"
        + "".join(f", {text}" for text in args.set + args.algo_set)
        + (f", {args.updates_per_step:g} updates per batched step" if args.updates_per_step != 1.0 else "")
    )
    cuts: list[int] = []
    for phase, steps in (("critic only", args.critic_warmup_steps), ("then all", args.finetune_steps)):
        if steps == 0:
            continue
        finetune(
            algo,
            env,
            ImitationConfig(critic_warmup_steps=steps, updates_per_step=args.updates_per_step)
            if phase == "critic only"
            else ImitationConfig(finetune_steps=steps, updates_per_step=args.updates_per_step),
            seed=args.seed,
        )
        cuts.append(algo.buffer.size)
        figures = probe(algo, expert, env.num_envs, probe_generator, cuts)
        print(f"after {steps} steps, {phase}: " + ", ".join(f"{k} {v:.3f}" for k, v in figures.items()), flush=True)
        if phase == "critic only" and args.fit_returns:
            for form in args.fit_form or ["plain"]:
                fresh = build_imitator("matd3", env, config, args.seed + 1)
                figures = fit_to_returns(
                    algo,
                    fresh,
                    expert,
                    env.num_envs,
                    cuts,
                    args.fit_returns,
                    probe_generator,
                    form,
                    args.return_horizon,
                )
                print(
                    f"a fresh {form} critic regressed on the returns, {args.fit_returns} epochs: "
                    + ", ".join(f"{k} {v:.3f}" for k, v in figures.items()),
                    flush=True,
                )


if __name__ == "__main__":
    main()
