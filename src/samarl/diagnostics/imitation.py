"""Can a learner's actor hold a tracking policy? Its actor trained to imitate the scripted controller.

The scripted controller (`samarl.env.scripted`) reads only an AUV's local observation, the same
one every actor gets, and tracks (tracking accuracy 0.93 on 4v2-calm's final-evaluation worlds,
docs/results/README.md). Here an algorithm's actor, with its own architecture and input
(observation and agent one-hot), is fitted by regression onto the scripted controller's actions,
with DAgger (Ross, Gordon and Bagnell 2011, "A Reduction of Imitation Learning and Structured
Prediction to No-Regret Online Learning"): round 0 collects the observations the scripted
controller visits; every later round drives the worlds with the fitted actor (its deterministic
action, as evaluated), labels the observations it visits with what the scripted controller would
have done, and refits on everything collected so far. The fitted actor is then evaluated like a
trained run (the final evaluation's protocol: deterministic policy, one episode in each of `episodes` worlds seeded
`2_000_000 + seed`) beside the scripted controller on the same worlds.

If the imitating actor tracks close to the scripted controller, the observation carries what
tracking needs and the actor can represent it: what a reinforcement learner lacks at a short budget
is the learning signal and the steps, not information or capacity. With `critic_warmup_steps` /
`finetune_steps` the imitating algorithm then goes on with its own updates (`finetune`), which
shows whether those updates keep a policy that tracks (docs/sa-marl-offpolicy.md: on 4v2-calm they do not).
This is a diagnostic, not a training method of the package: no algorithm is pretrained with it.

    python -m samarl.diagnostics.imitation --algo samarl --preset 4v2-calm --seeds 0,1,2
    python -m samarl.diagnostics.imitation --algo matd3 --critic-warmup-steps 8000 --finetune-steps 16000

The regression target is the scripted action in [-1, 1]^3 and the loss the mean squared error of
the actor's deterministic action: tanh(mean) for the squashed-Gaussian actors (SA-MARL, MASAC,
MAAC, DSBM), mu(o) for the deterministic ones (MADDPG, MATD3), the Gaussian mean for MAPPO and
MA-A3C (whose deterministic action clips it to [-1, 1]).
"""

from __future__ import annotations

import argparse
import math
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
from torch import nn

import samarl
from samarl.algos.core.agents import append_agent_id
from samarl.algos.core.networks import DeterministicTanhPolicy, TanhGaussianPolicy
from samarl.algos.core.trainer import Trainer, TrainerConfig
from samarl.algos.mappo import GaussianActor
from samarl.algos.registry import ALGORITHMS, algorithm_class, algorithm_config, make_algorithm
from samarl.env.config import parse_cli_override
from samarl.env.factory import resolve_config
from samarl.env.scripted import ScriptedController
from samarl.experiments.evaluate import run_episodes
from samarl.experiments.final_eval import final_eval_seed
from samarl.experiments.runs import write_json_atomic
from samarl.experiments.stats import mean_ci
from samarl.experiments.train import TRACKING_ALGO_DEFAULTS

METRICS = ("accuracy", "coverage", "distance_error_m", "collisions", "return")


def actor_action(actor: nn.Module, obs: torch.Tensor) -> torch.Tensor:
    """The actor's deterministic action, differentiable: obs [*, N, O] -> [*, N, A].

    Every algorithm's actor reads [o_i, e_i] (`append_agent_id`). A Gaussian actor without a
    squashing (MAPPO, MA-A3C) gives its mean unclipped, so the loss still has a gradient where the
    mean lies outside [-1, 1]."""
    x = append_agent_id(obs)
    if isinstance(actor, TanhGaussianPolicy):
        return torch.tanh(actor.distribution_params(x)[0])
    if isinstance(actor, DeterministicTanhPolicy):
        return actor(x)
    if isinstance(actor, GaussianActor):
        return actor.mean(x)
    raise TypeError(f"no deterministic action known for an actor of type {type(actor).__name__}")


def _has_replay(algo_name: str) -> bool:
    """Whether the algorithm learns from a replay buffer (its configuration has `buffer_size`)."""
    return "buffer_size" in algorithm_class(algo_name).config_class.model_fields


def actor_only(algo_name: str, buffer_rows: int = 1) -> dict[str, Any]:
    """Configuration overrides for an algorithm built for its actor: a replay buffer of
    `buffer_rows` rows where the algorithm has one (one when it is not used; the default 10^6 rows
    would allocate gigabytes). The actors of the batched on-policy core (SA-MARL, MAPPO) read their
    observations through running statistics that only collection updates: the imitator builds them
    without that normalisation, so the actor it fits is the one that acts. Nothing else differs from
    the algorithm's default configuration."""
    if _has_replay(algo_name):
        return {"buffer_size": buffer_rows}
    if "normalize_observations" in algorithm_class(algo_name).config_class.model_fields:
        return {"normalize_observations": False}
    return {}


def check_finetune(algo_name: str, config: "ImitationConfig") -> None:
    """Fine-tuning needs a replay buffer for both phases: refused for the on-policy algorithms."""
    if config.finetunes and not _has_replay(algo_name):
        raise ValueError(f"imitation: fine-tuning runs the off-policy algorithms only, not {algo_name!r}")


def finetune(algo, env, config: "ImitationConfig", seed: int, log=None) -> None:
    """Train the imitating algorithm with its own updates, in two phases of the package's `Trainer`
    (no random warm-up steps: the actor collects from the start, with its stochastic actions):
    `critic_warmup_steps` with the actor's learning rate at 0, then `finetune_steps` with every
    learning rate as configured. Off-policy algorithms only (their buffer holds both phases)."""
    groups = algo.actor_optim.param_groups
    rates = [group["lr"] for group in groups]
    with tempfile.TemporaryDirectory() as run_dir:
        for phase, steps in (("critic", config.critic_warmup_steps), ("all", config.finetune_steps)):
            if steps == 0:
                continue
            for group, rate in zip(groups, rates):
                group["lr"] = 0.0 if phase == "critic" else rate
            cfg = TrainerConfig(
                total_env_steps=steps,
                num_envs=env.num_envs,
                warmup_steps=0,
                eval_interval=0,
                updates_per_step=config.updates_per_step,
                checkpoint_interval=0,
                seed=seed,
                run_dir=str(Path(run_dir) / phase),
                progress=False,
            )
            trainer = Trainer(cfg, algo, env)
            try:
                summary = trainer.train()
            finally:
                trainer.close()
            if log is not None:
                log(
                    f"{algo.name} seed {seed} fine-tuning, {phase} updated: {steps} steps, {summary.get('updates')} updates"
                )
    for group, rate in zip(groups, rates):
        group["lr"] = rate


@dataclass
class ImitationConfig:
    preset: str = "4v2-calm"
    num_envs: int = 16
    """Worlds collected side by side in each round."""
    rounds: int = 4
    """Round 0 follows the scripted controller, rounds 1.. the fitted actor (DAgger)."""
    steps_per_round: int = 400
    """Batched steps per round (400: one whole episode of the preset in every world)."""
    epochs: int = 20
    """Passes over all rows collected so far, after each round."""
    batch_size: int = 1024
    lr: float = 1e-3
    episodes: int = 20
    """Evaluation worlds (at least 20: the metric's minimum)."""
    critic_warmup_steps: int = 0
    """Fine-tuning, phase 1: environment steps of the algorithm's own updates with the actor's
    learning rate at 0, so its critic learns the imitating policy's values first (0: no fine-tuning)."""
    finetune_steps: int = 0
    """Fine-tuning, phase 2: environment steps of the algorithm's own updates, actor included."""
    updates_per_step: float = 1.0
    """Fine-tuning: algorithm updates per batched environment step (the trainer's `updates_per_step`)."""
    overrides: dict[str, Any] = field(default_factory=dict)
    """Scenario overrides with dotted keys ({"network.kind": "ideal"}), for training and evaluation worlds."""
    algo_overrides: dict[str, Any] = field(default_factory=dict)
    """Algorithm configuration overrides ({"actor_lr": 1e-4}); they may change the actor built too."""

    def __post_init__(self) -> None:
        for name in ("num_envs", "rounds", "steps_per_round", "epochs", "batch_size", "episodes"):
            if getattr(self, name) < 1:
                raise ValueError(f"imitation: {name} = {getattr(self, name)} must be at least 1")
        if not (self.lr > 0 and math.isfinite(self.lr)):
            raise ValueError(f"imitation: lr = {self.lr} must be a positive finite number")
        for name in ("critic_warmup_steps", "finetune_steps"):
            if getattr(self, name) < 0:
                raise ValueError(f"imitation: {name} = {getattr(self, name)} must be at least 0")
        if not (self.updates_per_step > 0 and math.isfinite(self.updates_per_step)):
            raise ValueError(f"imitation: updates_per_step = {self.updates_per_step} must be a positive finite number")

    @property
    def finetunes(self) -> bool:
        return self.critic_warmup_steps + self.finetune_steps > 0


def _collect(env, expert: ScriptedController, actor: nn.Module | None, result, steps: int):
    """`steps` batched steps driven by the expert (actor None) or by the actor's deterministic
    action; returns the visited observations [steps * B * N, O], their expert labels and the last
    StepResult (the worlds auto-reset, so collection continues where it stopped)."""
    obs_rows, label_rows = [], []
    for _ in range(steps):
        obs = result.obs
        with torch.no_grad():
            label = expert(obs)
            action = label if actor is None else actor_action(actor, obs).clamp(-1.0, 1.0)
        obs_rows.append(obs.reshape(-1, obs.shape[-1]).clone())
        label_rows.append(label.reshape(-1, label.shape[-1]))
        result = env.step(action)
    return torch.cat(obs_rows), torch.cat(label_rows), result


def imitation_loss(actor: nn.Module, obs: torch.Tensor, labels: torch.Tensor, n_agents: int) -> torch.Tensor:
    """Mean squared error of the actor's deterministic action against the labels: rows of
    observations [R, O] (or agent sets [R / N, N, O]) and their labels [R, A]."""
    sets = obs.reshape(-1, n_agents, obs.shape[-1])
    return (actor_action(actor, sets) - labels.reshape(sets.shape[0], n_agents, -1)).pow(2).mean()


def _fit(
    actor: nn.Module,
    optim: torch.optim.Optimizer,
    obs: torch.Tensor,
    labels: torch.Tensor,
    n_agents: int,
    epochs: int,
    batch_size: int,
    generator: torch.Generator,
) -> float:
    """Minibatch regression of the actor's deterministic action onto the labels; returns the mean
    loss of the last epoch. Rows are grouped back into whole [N, O] agent sets, because the
    actor's input carries the agent's one-hot."""
    sets = obs.view(-1, n_agents, obs.shape[-1])
    targets = labels.view(-1, n_agents, labels.shape[-1])
    per_batch = max(1, batch_size // n_agents)
    last = float("nan")
    for _ in range(epochs):
        order = torch.randperm(sets.shape[0], generator=generator)
        total, count = 0.0, 0
        for i in range(0, len(order), per_batch):
            idx = order[i : i + per_batch]
            loss = imitation_loss(actor, sets[idx], targets[idx], n_agents)
            optim.zero_grad(set_to_none=True)
            loss.backward()
            optim.step()
            total, count = total + float(loss.detach()) * len(idx), count + len(idx)
        last = total / count
    return last


def _metrics(env, policy, seed: int) -> dict[str, float]:
    metrics, _ = run_episodes(env, policy, seed=seed)
    return {k: float(np.mean(metrics[k])) for k in METRICS}


def build_imitator(algo_name: str, env, config: ImitationConfig, seed: int):
    """`algo_name` for `env` with its default configuration, the tracking task's settings that
    `samarl train` applies (`TRACKING_ALGO_DEFAULTS`: gamma 0.99), a replay buffer for the
    fine-tuning phases (`actor_only`) and `config.algo_overrides`."""
    check_finetune(algo_name, config)
    rows = max(1, config.critic_warmup_steps + config.finetune_steps)
    overrides = {**TRACKING_ALGO_DEFAULTS, **actor_only(algo_name, rows), **config.algo_overrides}
    return make_algorithm(algo_name, env.spec, overrides, seed=seed)


def dagger(algo, env, config: ImitationConfig, seed: int, log=None) -> dict[str, Any]:
    """Fit `algo.actor` to the scripted controller on `env` (auto-resetting): `config.rounds`
    DAgger rounds (round 0 driven by the scripted controller, the later ones by the actor), each
    refitting on every row so far. Returns the loss after each round's fit and, on round 0's rows,
    the untrained actor's loss and the zero action's (the scales to read the fitted loss against)."""
    actor, expert = algo.actor, ScriptedController.for_env(env)
    optim = torch.optim.Adam(actor.parameters(), lr=config.lr)
    generator = torch.Generator().manual_seed(seed)
    obs_all, label_all, losses = [], [], []
    result = env.reset(seed=seed)
    for round_index in range(config.rounds):
        obs, labels, result = _collect(env, expert, actor if round_index > 0 else None, result, config.steps_per_round)
        obs_all.append(obs)
        label_all.append(labels)
        if round_index == 0:
            with torch.no_grad():
                untrained_loss = float(imitation_loss(actor, obs, labels, env.n_agents))
            zero_action_loss = float(labels.pow(2).mean())
        loss = _fit(
            actor,
            optim,
            torch.cat(obs_all),
            torch.cat(label_all),
            env.n_agents,
            config.epochs,
            config.batch_size,
            generator,
        )
        losses.append(loss)
        if log is not None:
            scale = f" (untrained {untrained_loss:.4f}, zero action {zero_action_loss:.4f})" if round_index == 0 else ""
            log(
                f"{algo.name} seed {seed} round {round_index}: {sum(len(o) for o in obs_all)} rows, "
                f"loss {loss:.5f}{scale}"
            )
    return {"losses": losses, "untrained_loss": untrained_loss, "zero_action_loss": zero_action_loss}


def imitate(
    algo_name: str, seed: int, config: ImitationConfig | None = None, log=None, scripted: dict[str, float] | None = None
) -> dict[str, Any]:
    """Fit `algo_name`'s actor (`build_imitator`) to the scripted controller (`dagger`), optionally
    fine-tune it (`finetune`), and evaluate it and the scripted controller on the same worlds.
    Returns `dagger`'s losses and the policies' metrics (means over the evaluation
    episodes). `scripted`: the scripted controller's metrics on these worlds, if already measured
    (they depend on the preset, the seed and the number of episodes only)."""
    c = config or ImitationConfig()
    check_finetune(algo_name, c)  # an unknown name fails here, with the allowed ones (`algorithm_class`)
    env = samarl.make_env(c.preset, num_envs=c.num_envs, seed=seed, autoreset=True, overrides=c.overrides)
    algo = build_imitator(algo_name, env, c, seed)
    fitted = dagger(algo, env, c, seed, log)
    eval_seed = final_eval_seed(seed)
    eval_env = samarl.make_env(c.preset, num_envs=c.episodes, seed=eval_seed, overrides=c.overrides)
    imitated = _metrics(eval_env, lambda obs: algo.act(obs, None, deterministic=True), eval_seed)
    if scripted is None:
        scripted = _metrics(eval_env, ScriptedController.for_env(eval_env), eval_seed)
    out = {
        "algo": algo_name,
        "seed": seed,
        "eval_seed": eval_seed,
        **fitted,
        "imitation": imitated,
        "scripted": scripted,
    }
    if c.finetunes:
        finetune(algo, env, c, seed, log)
        out["finetuned"] = _metrics(eval_env, lambda obs: algo.act(obs, None, deterministic=True), eval_seed)
    return out


def _policies(result: dict[str, Any]) -> tuple[str, ...]:
    return ("imitation", "finetuned", "scripted") if "finetuned" in result else ("imitation", "scripted")


def summary_table(results: Sequence[dict[str, Any]]) -> str:
    """Markdown: every seed's metrics of the imitating actor and of the scripted controller, then,
    for an algorithm run on several seeds, the mean over them with its 95 % t-interval."""
    lines = ["| algorithm | seed | policy | " + " | ".join(METRICS) + " |", "|---|---:|---|" + "---:|" * len(METRICS)]
    for r in results:
        for policy in _policies(r):
            cells = " | ".join(f"{r[policy][k]:.3f}" if k != "return" else f"{r[policy][k]:.1f}" for k in METRICS)
            lines.append(f"| {r['algo']} | {r['seed']} | {policy} | {cells} |")
    for algo in dict.fromkeys(r["algo"] for r in results):
        rows = [r for r in results if r["algo"] == algo]
        if len(rows) < 2:  # one seed gives no interval
            continue
        for policy in _policies(rows[0]):
            cells = []
            for k in METRICS:
                s = mean_ci([r[policy][k] for r in rows])
                cells.append(f"{s.mean:.3f} [{s.low:.3f}, {s.high:.3f}]")
            lines.append(f"| {algo} | mean of {len(rows)} | {policy} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> list[dict[str, Any]]:
    defaults = ImitationConfig()
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--algo",
        action="append",
        choices=sorted(ALGORITHMS),
        help="algorithm whose actor imitates (repeatable; default samarl)",
    )
    p.add_argument("--preset", default=defaults.preset)
    p.add_argument("--seeds", default="0,1,2", help="comma-separated seeds")
    p.add_argument("--rounds", type=int, default=defaults.rounds)
    p.add_argument("--steps-per-round", type=int, default=defaults.steps_per_round)
    p.add_argument("--num-envs", type=int, default=defaults.num_envs)
    p.add_argument("--epochs", type=int, default=defaults.epochs)
    p.add_argument("--episodes", type=int, default=defaults.episodes)
    p.add_argument(
        "--critic-warmup-steps",
        type=int,
        default=defaults.critic_warmup_steps,
        help="then fine-tune: environment steps of updates with the actor frozen (off-policy algorithms)",
    )
    p.add_argument(
        "--finetune-steps",
        type=int,
        default=defaults.finetune_steps,
        help="then environment steps of the algorithm's own updates, actor included",
    )
    p.add_argument(
        "--updates-per-step",
        type=float,
        default=defaults.updates_per_step,
        help="fine-tuning: algorithm updates per batched environment step",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.FIELD=VALUE",
        help="scenario override, as for `samarl evaluate` (repeatable)",
    )
    p.add_argument(
        "--algo-set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="algorithm configuration override, as for `samarl train` (repeatable)",
    )
    p.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    args = p.parse_args(argv)
    torch.set_num_threads(1)  # as the trainer runs
    try:
        seeds = [int(s) for s in args.seeds.split(",")]
    except ValueError:
        p.error(f"--seeds {args.seeds!r}: give comma-separated integers, e.g. 0,1,2")
    try:  # a bad setting or scenario fails here, before any work, with what was wrong
        config = ImitationConfig(
            preset=args.preset,
            num_envs=args.num_envs,
            rounds=args.rounds,
            steps_per_round=args.steps_per_round,
            epochs=args.epochs,
            episodes=args.episodes,
            critic_warmup_steps=args.critic_warmup_steps,
            finetune_steps=args.finetune_steps,
            updates_per_step=args.updates_per_step,
            overrides=dict(parse_cli_override(text) for text in args.set),
            algo_overrides=dict(parse_cli_override(text) for text in args.algo_set),
        )
        resolve_config(config.preset, config.overrides)
        for algo in args.algo or ["samarl"]:
            check_finetune(algo, config)
            algorithm_config(algo, {**TRACKING_ALGO_DEFAULTS, **config.algo_overrides})
    except ValueError as error:  # ConfigError included
        p.error(str(error))
    results: list[dict[str, Any]] = []
    for algo in args.algo or ["samarl"]:
        for seed in seeds:
            reference = next((r["scripted"] for r in results if r["seed"] == seed), None)
            results.append(imitate(algo, seed, config, log=print, scripted=reference))
    print(
        f"\n{args.preset}: {config.rounds} rounds of {config.steps_per_round} steps x {config.num_envs} worlds, "
        f"{config.episodes} evaluation worlds per seed (seed 2,000,000 + seed)\n"
    )
    print(summary_table(results))
    if args.json:
        write_json_atomic(args.json, {"config": asdict(config), "results": results})
    return results


if __name__ == "__main__":
    main()
