"""The batched on-policy core: PPO over thousands of worlds, shared by MAPPO and SA-MARL.

The practice that trains policies on batched simulators (Schulman et al. 2017; Yu et al. 2022;
Huang et al. 2022, "The 37 implementation details of PPO"; Rudin et al. 2022 on Isaac Gym): B
worlds step together for a short rollout of T steps, every agent of every world is a row of one
batch (T * B * N samples), the policy is updated for a few epochs of large minibatches, the
rollout is thrown away. With B = 1024 a rollout of 32 steps holds 131,072 samples of 4v2.

One algorithm on this core is a subclass that says how its critic values a state, on *value
channels* (one reward stream each): MAPPO has one channel (the total reward), SA-MARL two (the
scene and the general reward, fused into one advantage by its scene weights). The core does the
rest, in this order per rollout (`update`):

    1. values of every stored state and of the states the rollout ended in, per channel;
    2. GAE per channel (`samarl.algos.core.returns.gae`), the returns as value targets;
    3. the subclass fuses the channels' advantages into one per sample (`fuse_advantages`);
    4. `ppo_epochs` passes of `num_minibatches` minibatches: the clipped surrogate for the actor,
       the subclass's critic loss for the critic, each with its own Adam.

What the core does for every algorithm on it (each a switch in `OnPolicyConfig`):
- **Observation normalisation** (running mean and variance of every input, updated while
  collecting; the actor's normalised inputs are stored, so the ratio compares like with like).
- **Reward scaling** per channel by the running standard deviation of the discounted return
  (the `NormalizeReward` of Gymnasium and the PPO reference code), so one learning rate serves
  rewards of any scale.
- **Gaussian policy with a learned, state-independent std**, actions clipped to [-1, 1] for the
  environment and the ratio taken on the unclipped sample (as `samarl.algos.mappo`).
- **Linear learning-rate annealing** to zero, when the trainer reports progress (`set_progress`):
  over the whole run, or held constant for the first `anneal_start` of it and then falling to zero
  over the rest (the "stable, then decay" schedule: fast learning early, a settled policy at the end).
- **Truncation bootstraps** from the episode's final state (`final_obs`), termination cuts.

The collection cost is one batched forward of the actor per step; nothing loops over worlds or
agents in Python.
"""

from __future__ import annotations

import abc
import math
from typing import Any, ClassVar, Sequence

import types

import torch
from pydantic import Field
from torch import nn

from samarl.algos.core.agents import AgentInputs, append_agent_id
from samarl.algos.core.base import AlgorithmBase, optimizer_step
from samarl.algos.core.networks import MLP, Activation
from samarl.algos.core.normalization import RunningMeanStd, ValueNorm
from samarl.algos.core.returns import gae
from samarl.configbase import StrictModel
from samarl.env.spec import EXTRAS, EnvSpec, StepResult


class OnPolicyConfig(StrictModel):
    gamma: float = Field(0.99, gt=0.0, le=1.0, description="discount factor")
    gae_lambda: float = Field(0.95, ge=0.0, le=1.0, description="GAE lambda")
    rollout_length: int = Field(32, ge=1, description="steps per world collected before each update")
    ppo_epochs: int = Field(4, ge=1, description="passes over each rollout")
    num_minibatches: int = Field(8, ge=1, description="minibatches per epoch (the T * B * N samples split evenly)")
    clip_eps: float = Field(0.2, gt=0.0, description="PPO ratio clip epsilon")
    entropy_coef: float = Field(0.0, ge=0.0, description="entropy bonus")
    actor_lr: float = Field(3e-4, gt=0.0)
    critic_lr: float = Field(3e-4, gt=0.0)
    anneal_lr: bool = Field(True, description="learning rates fall linearly to 0 over the run (trainer progress)")
    anneal_start: float = Field(
        0.0,
        ge=0.0,
        lt=1.0,
        description="with anneal_lr: the share of the run at the "
        "full rate before the linear fall to 0 begins (0: the fall spans the run)",
    )
    adam_eps: float = Field(1e-5, gt=0.0)
    max_grad_norm: float | None = Field(0.5, gt=0.0, description="gradient-norm clip; None turns it off")
    hidden: tuple[int, ...] = Field((128, 128), min_length=1, description="MLP widths of the actor")
    activation: Activation = "tanh"
    initial_action_std: float = Field(0.5, gt=0.0, description="sigma of the Gaussian policy at initialisation")
    normalize_observations: bool = Field(True, description="running mean/std normalisation of actor and critic inputs")
    normalize_rewards: bool = Field(True, description="divide each reward channel by the std of its discounted return")
    value_normalization: bool = Field(False, description="values learned on normalised targets (MAPPO's ValueNorm)")
    value_clip_eps: float | None = Field(
        None, gt=0.0, description="clipped value loss (MAPPO); None: plain squared error"
    )
    critic_warmup_updates: int = Field(
        0,
        ge=0,
        description="the first updates of a run train the critic alone, the actor held (for a "
        "warm-started policy: its critic learns the policy's values before the policy moves)",
    )


# ---------------------------------------------------------------------------- the policy


class GaussianActor(nn.Module):
    """pi(u | x) = N(mu(x), diag(sigma^2)), sigma = exp(log_std) a learned vector (state-independent).

    The mean MLP is orthogonally initialised with a last-layer gain of 0.01 (the PPO and MAPPO
    convention), so the initial policy is centred on zero with std `initial_std` in every dimension."""

    def __init__(
        self,
        in_dim: int,
        act_dim: int,
        hidden: Sequence[int],
        activation: Activation,
        layer_norm: bool,
        initial_std: float,
    ) -> None:
        super().__init__()
        self.mean = MLP(in_dim, act_dim, hidden, activation, layer_norm, orthogonal_init=True, output_gain=0.01)
        self.log_std = nn.Parameter(torch.full((act_dim,), math.log(initial_std)))

    def distribution(self, x: torch.Tensor) -> torch.distributions.Normal:
        """x [*, in] -> a diagonal Gaussian over u [*, A] (log_prob / entropy summed over A by the caller)."""
        mean = self.mean(x)
        return torch.distributions.Normal(mean, self.log_std.exp().expand_as(mean), validate_args=False)

    @torch.no_grad()
    def sample(self, x: torch.Tensor, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        """u = mu + sigma * eps, eps from `generator`; returns (u [*, A], log pi(u|x) [*])."""
        dist = self.distribution(x)
        eps = torch.randn(dist.loc.shape, generator=generator, device=dist.loc.device, dtype=dist.loc.dtype)
        u = dist.loc + dist.scale * eps
        return u, dist.log_prob(u).sum(-1)


def clipped_surrogate(
    dist: torch.distributions.Normal,
    raw_action: torch.Tensor,
    old_log_prob: torch.Tensor,
    advantage: torch.Tensor,
    clip_eps: float,
    entropy_coef: float,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """L^CLIP = -E[ min(rho A, clip(rho, 1 - eps, 1 + eps) A) ] - c_H E[ H(pi(. | o)) ],
    rho = pi(u | o) / pi_old(u | o)   (Schulman et al. 2017, eq. 7). raw_action [M, A]; old_log_prob, advantage [M]."""
    log_ratio = dist.log_prob(raw_action).sum(-1) - old_log_prob
    ratio = log_ratio.exp()
    surrogate = torch.min(ratio * advantage, ratio.clamp(1.0 - clip_eps, 1.0 + clip_eps) * advantage)
    entropy = dist.entropy().sum(-1).mean()
    with torch.no_grad():
        stats = {
            "approx_kl": ((ratio - 1.0) - log_ratio).mean(),  # Schulman's unbiased KL estimator
            "clip_fraction": ((ratio - 1.0).abs() > clip_eps).float().mean(),
            "entropy": entropy,
        }
    return -surrogate.mean() - entropy_coef * entropy, stats


# ---------------------------------------------------------------------------- storage


class ReturnScale(nn.Module):
    """Reward scaling per channel: r / sqrt(Var[G] + eps), G_t = gamma G_{t-1} (1 - done) + r_t the
    running discounted return of every (world, agent), its variance pooled over worlds and agents."""

    def __init__(self, num_envs: int, n_agents: int, channels: int, gamma: float) -> None:
        super().__init__()
        self.gamma = gamma
        self.stats = RunningMeanStd(channels)
        self.register_buffer("running", torch.zeros(num_envs, n_agents, channels))

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs) -> None:
        # The running returns are shaped by the trainer's worlds: take the saved shape.
        key = prefix + "running"
        if key in state_dict:
            self.running = torch.zeros_like(state_dict[key], device=self.running.device)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    @torch.no_grad()
    def __call__(self, reward: torch.Tensor, done: torch.Tensor) -> torch.Tensor:
        """reward [B, N, C], done [B] -> scaled reward [B, N, C]; the episodes that ended restart G."""
        if self.running.shape != reward.shape:  # the trainer's worlds, built after the algorithm
            self.running = torch.zeros_like(reward)
        self.running.mul_(self.gamma).add_(reward)
        self.stats.update(self.running)
        self.running[done] = 0.0
        return reward / torch.sqrt(self.stats.var.to(reward.dtype) + 1e-8)


class Rollout:
    """T batched steps in preallocated tensors, [T, B, N, ...], filled by `add`, read by `update`."""

    def __init__(self, length: int) -> None:
        self.length = length
        self.t = 0
        self.data: dict[str, torch.Tensor] = {}
        # (t, world ids, final obs, final state, state extras) of the episodes that ended in the rollout.
        self.ended: list[tuple[int, torch.Tensor, torch.Tensor, torch.Tensor, dict[str, torch.Tensor]]] = []
        self.last: Any = None  # the StepResult after the last stored step (its obs, state, extras)

    @property
    def full(self) -> bool:
        return self.t >= self.length

    def add(self, **fields: torch.Tensor) -> None:
        if self.full:
            raise RuntimeError(f"the rollout already holds its {self.length} steps; learn from it first")
        for name, value in fields.items():
            if (
                name not in self.data
                or self.data[name].shape[1:] != value.shape
                or self.data[name].dtype != value.dtype
            ):
                self.data[name] = torch.empty((self.length, *value.shape), dtype=value.dtype, device=value.device)
            self.data[name][self.t] = value
        self.t += 1

    def clear(self) -> None:
        self.t = 0
        self.ended = []
        self.last = None

    def state_dict(self) -> dict[str, Any]:
        last = self.last
        return {
            "t": self.t,
            "data": {k: v[: self.t].cpu() for k, v in self.data.items()},
            "ended": [(t, ids.cpu(), o.cpu(), s.cpu(), _to(g, "cpu")) for t, ids, o, s, g in self.ended],
            "last": None
            if last is None
            else {"obs": last.obs.cpu(), "state": last.state.cpu(), "extras": _to(last.extras, "cpu")},
        }

    def load_state_dict(self, state: dict[str, Any], device: torch.device) -> None:
        self.clear()
        self.data = {}
        for name, value in state["data"].items():
            self.data[name] = torch.empty((self.length, *value.shape[1:]), dtype=value.dtype, device=device)
            self.data[name][: state["t"]] = value.to(device)
        self.t = state["t"]
        # A checkpoint written before the extras were named held the topology alone, in their place.
        self.ended = [
            (t, ids.to(device), o.to(device), s.to(device), _to(g if isinstance(g, dict) else {"topology": g}, device))
            for t, ids, o, s, g in state["ended"]
        ]
        last = state.get("last")
        # What the bootstrap reads of the state after the last stored step (a StepResult while collecting).
        if last is None:
            self.last = None
        else:
            extras = last.get("extras", {k: v for k, v in last.items() if k not in ("obs", "state")})
            self.last = types.SimpleNamespace(
                obs=last["obs"].to(device), state=last["state"].to(device), extras=_to(extras, device)
            )


def _to(tensors: dict[str, torch.Tensor], device: torch.device | str) -> dict[str, torch.Tensor]:
    return {k: v.to(device) for k, v in tensors.items()}


# ---------------------------------------------------------------------------- the algorithm


class OnPolicyAlgorithm(AlgorithmBase, abc.ABC):
    """PPO on batched worlds; a subclass supplies the critic (`critic`, `critic_values`,
    `critic_loss`), the reward channels (`channel_rewards`) and their fusion (`fuse_advantages`).

    Trainer contract: `warmup_steps = 0`, `updates_per_step = 1`; `ready()` is True once a rollout
    is full and `update()` runs all its epochs."""

    channels: ClassVar[tuple[str, ...]] = ("total",)
    default_num_envs: ClassVar[int] = 256  # learned faster than 1024 at equal steps and wall time (docs/learning.md)
    checkpointed = (
        "actor",
        "critic",
        "actor_optim",
        "critic_optim",
        "obs_norm",
        "state_norm",
        "return_scale",
        "value_norm",
    )
    config: OnPolicyConfig

    def __init__(
        self, spec: EnvSpec, config: OnPolicyConfig, *, device: torch.device | str = "cpu", seed: int = 0
    ) -> None:
        super().__init__(spec, config, device=device, seed=seed)
        n, o = spec.n_agents, spec.obs_dim
        self.obs_norm = RunningMeanStd(o).to(self.device)
        self.state_norm = RunningMeanStd(spec.state_dim).to(self.device)
        self.return_scale = ReturnScale(1, n, len(self.channels), config.gamma).to(self.device)
        self.value_norm = ValueNorm(len(self.channels)).to(self.device)
        self.rollout = Rollout(config.rollout_length)
        self.state_extras = tuple(name for name in self.extras if EXTRAS[name].kind == "state")  # stored per step
        self._behaviour: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None  # actor input, u, log pi(u)
        self.progress = 0.0

    def build_actor(self) -> GaussianActor:
        c = self.config
        return GaussianActor(
            self.spec.obs_dim + self.spec.n_agents,
            self.spec.act_dim,
            c.hidden,
            c.activation,
            False,
            c.initial_action_std,
        ).to(self.device)

    def build_optimizers(self) -> None:
        c = self.config
        self.actor_optim = torch.optim.Adam(self.actor.parameters(), lr=c.actor_lr, eps=c.adam_eps)
        self.critic_optim = torch.optim.Adam(self.critic.parameters(), lr=c.critic_lr, eps=c.adam_eps)

    # ------------------------------------------------------------------------ inputs

    def actor_input(self, obs: torch.Tensor) -> torch.Tensor:
        """[norm(o_i), e_i]: obs [*, N, O] -> [*, N, O + N]."""
        if self.config.normalize_observations:
            obs = self.obs_norm.normalize(obs)
        return append_agent_id(obs)

    def critic_state(self, obs: torch.Tensor, state: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The normalised (obs [*, N, O], state [*, S]) the critic reads."""
        if self.config.normalize_observations:
            return self.obs_norm.normalize(obs), self.state_norm.normalize(state)
        return obs, state

    # ------------------------------------------------------------------------ what a subclass gives

    def critic_input(self, obs: torch.Tensor, state: torch.Tensor) -> AgentInputs:
        """Every agent's critic input from normalised obs [*, N, O] and state [*, S]: the agent-specific
        global state [x, o_i, e_i] (a subclass may read less), held factored (x once per world)."""
        return AgentInputs(state, append_agent_id(obs))

    @abc.abstractmethod
    def critic_forward(
        self, x: AgentInputs, topology: torch.Tensor | None
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Values per channel [*, N, C] of the critic inputs x (rows [*, N, D]), and whatever else the
        critic computed on the way (scene logits) for `fuse_advantages` / `critic_loss`."""

    def critic_values(
        self, obs: torch.Tensor, state: torch.Tensor, topology: torch.Tensor | None
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """`critic_forward` of normalised (obs [*, N, O], state [*, S])."""
        return self.critic_forward(self.critic_input(obs, state), topology)

    def channel_rewards(self, after: StepResult) -> torch.Tensor:
        """The reward of each channel [B, N, C]."""
        return after.reward.unsqueeze(-1)

    def fuse_advantages(self, advantages: torch.Tensor, extras: dict[str, torch.Tensor]) -> torch.Tensor:
        """[M, C] -> [M]: the one advantage the actor follows."""
        return advantages[:, 0]

    def critic_loss(
        self, values: torch.Tensor, batch: dict[str, torch.Tensor], extras: dict[str, torch.Tensor]
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """The value error summed over channels (`value_error`); values [M, C], batch["target"] and
        batch["old_value"] [M, C]. A subclass adds its own terms."""
        return self.value_error(values, batch["old_value"], batch["target"]), {}

    def value_error(self, values: torch.Tensor, old_values: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
        """E[sum_c (V - R)^2], or with `value_clip_eps` MAPPO's clipped form
        E[sum_c max((V - R)^2, (V_old + clip(V - V_old, -eps, eps) - R)^2)]   (Yu et al. 2022, app. A). All [M, C]."""
        error = (values - targets) ** 2
        eps = self.config.value_clip_eps
        if eps is not None:
            clipped = old_values + (values - old_values).clamp(-eps, eps)
            error = torch.max(error, (clipped - targets) ** 2)
        return error.sum(-1).mean()

    # ------------------------------------------------------------------------ acting

    @torch.no_grad()
    def act(self, obs: torch.Tensor, state: torch.Tensor | None, *, deterministic: bool) -> torch.Tensor:
        """obs [B, N, O] -> a [B, N, A] = clip(u, -1, 1), u ~ pi(. | o_i, e_i); clip(mu) when deterministic.

        A stochastic call updates the observation statistics first and remembers (input, u, log pi(u))
        for the `record` that follows it."""
        obs = obs.to(self.device)
        if deterministic:
            return self.actor.mean(self.actor_input(obs)).clamp(-1.0, 1.0)
        if self.config.normalize_observations:
            self.obs_norm.update(obs)
        x = self.actor_input(obs)
        u, log_prob = self.actor.sample(x, self.generator)
        self._behaviour = (x, u, log_prob)
        return u.clamp(-1.0, 1.0)

    def record(self, before: StepResult, actions: torch.Tensor, after: StepResult) -> None:
        if self._behaviour is None or not torch.equal(actions.to(self.device), self._behaviour[1].clamp(-1.0, 1.0)):
            raise ValueError(
                f"{self.name} learns on-policy: record() takes the actions of the act(deterministic=False) call "
                "just before it (train with warmup_steps=0)"
            )
        x, u, log_prob = self._behaviour
        self._behaviour = None
        if self.config.normalize_observations:
            self.state_norm.update(before.state)
        done = after.done.to(self.device)
        reward = self.channel_rewards(after).to(self.device)
        if self.config.normalize_rewards:
            reward = self.return_scale(reward, done)
        self.rollout.add(
            actor_input=x,
            raw_action=u,
            log_prob=log_prob,
            reward=reward,
            obs=before.obs.to(self.device),
            state=before.state.to(self.device),
            **{name: before.extras[name].to(self.device) for name in self.state_extras},
            terminated=after.terminated.to(self.device),
            truncated=after.truncated.to(self.device),
        )
        if bool(done.any()):
            ids = torch.nonzero(done).squeeze(-1)
            final_obs = after.final_obs if after.final_obs is not None else after.obs
            final_state = after.final_state if after.final_state is not None else after.state
            # The extras at the final state: the environment has reset, so after's belong to the
            # next episode; the step before's are the closest (the replay buffer's choice too).
            self.rollout.ended.append(
                (
                    self.rollout.t - 1,
                    ids,
                    final_obs[ids].to(self.device),
                    final_state[ids].to(self.device),
                    {name: before.extras[name][ids].to(self.device) for name in self.state_extras},
                )
            )
        self.rollout.last = after

    def ready(self) -> bool:
        return self.rollout.full

    def set_progress(self, fraction: float) -> None:
        """The trainer's share of the budget done, in [0, 1]: the learning rates' annealing."""
        self.progress = min(max(float(fraction), 0.0), 1.0)
        if self.config.anneal_lr:
            start = self.config.anneal_start
            scale = min((1.0 - self.progress) / (1.0 - start), 1.0)
            for optim, lr in ((self.actor_optim, self.config.actor_lr), (self.critic_optim, self.config.critic_lr)):
                for group in optim.param_groups:
                    group["lr"] = lr * scale

    # ------------------------------------------------------------------------ warm start

    @torch.no_grad()
    def warm_start(self, source: "OnPolicyAlgorithm") -> None:
        """Start from `source`'s trained policy: its actor and observation statistics, on a scenario of
        any team size with the same observation and action sizes (the observation is the agent's own,
        docs/environment.md). The actor reads [norm(o_i), e_i], whose one-hot e_i has one column per
        agent: agent i takes the columns of the source's agent i mod N_source, so every agent starts
        as the source acts on its own observation (a 12v4 policy on 48v16: four copies of the team).
        The critic starts fresh: it reads the global state, whose size grows with the team."""
        if source.name != self.name:
            raise ValueError(f"a {self.name} run cannot start from a {source.name} policy")
        ours, theirs = self.spec, source.spec
        if (ours.obs_dim, ours.act_dim) != (theirs.obs_dim, theirs.act_dim):
            raise ValueError(
                f"the policy to start from reads {theirs.obs_dim} observation and writes {theirs.act_dim} action "
                f"values per agent, this scenario {ours.obs_dim} and {ours.act_dim}: they must be equal"
            )
        o, n = ours.obs_dim, ours.n_agents
        params = dict(source.actor.state_dict())
        for key, value in self.actor.state_dict().items():
            given = params[key]
            if given.shape != value.shape:  # the first layer: columns [o_i, e_i]
                if given.shape[-1] != o + theirs.n_agents or value.shape[-1] != o + n:
                    raise ValueError(f"actor parameter {key!r}: {tuple(given.shape)} cannot start {tuple(value.shape)}")
                ids = o + torch.arange(n, device=given.device) % theirs.n_agents  # each agent's source id column
                given = torch.cat([given[..., :o], given[..., ids]], dim=-1)
            value.copy_(given)
        self.obs_norm.load_state_dict(source.obs_norm.state_dict())

    # ------------------------------------------------------------------------ learning

    def denormalized(self, values: torch.Tensor) -> torch.Tensor:
        return self.value_norm.denormalize(values) if self.config.value_normalization else values

    @torch.no_grad()
    def advantages_and_returns(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, dict[str, torch.Tensor]]:
        """GAE per channel on the stored rollout: (advantages [T, B, N, C], returns [T, B, N, C],
        the critic's outputs [T, B, N, C] (normalised units with value normalisation), its extras
        at the stored states, each [T, B, N, ...])."""
        c, d = self.config, self.rollout.data
        last = self.rollout.last
        obs = torch.cat([d["obs"], last.obs.to(self.device)[None]])  # [T + 1, B, N, O]
        state = torch.cat([d["state"], last.state.to(self.device)[None]])
        topology = (
            torch.cat([d["topology"], last.extras["topology"].to(self.device)[None]]) if "topology" in d else None
        )
        values, extras = self.critic_values(*self.critic_state(obs, state), topology)  # [T + 1, B, N, C]
        next_values = values[1:].clone()
        for t, ids, final_obs, final_state, final_extras in self.rollout.ended:
            v, _ = self.critic_values(*self.critic_state(final_obs, final_state), final_extras.get("topology"))
            next_values[t, ids] = v
        advantages, returns = gae(
            d["reward"],
            self.denormalized(values[:-1]),
            self.denormalized(next_values),
            d["terminated"],
            d["truncated"],
            c.gamma,
            c.gae_lambda,
        )
        return advantages, returns, values[:-1], {k: v[:-1] for k, v in extras.items()}

    def update(self) -> dict[str, float]:
        """Learn from the stored rollout for `ppo_epochs` epochs of `num_minibatches` minibatches, then clear it."""
        c, d = self.config, self.rollout.data
        advantages, returns, old_values, extras = self.advantages_and_returns()
        C = len(self.channels)
        if c.value_normalization:
            self.value_norm.update(returns.reshape(-1, C))
            targets = self.value_norm.normalize(returns)
        else:
            targets = returns
        adv = self.fuse_advantages(advantages.reshape(-1, C), {k: v.flatten(0, 2) for k, v in extras.items()})
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        T, B, N = d["log_prob"].shape
        flat = {
            "actor_input": d["actor_input"].flatten(0, 2),
            "raw_action": d["raw_action"].flatten(0, 2),
            "log_prob": d["log_prob"].flatten(),
            "advantage": adv,
            "target": targets.reshape(-1, C),
            "old_value": old_values.reshape(-1, C),
        }
        if "scene" in d:
            flat["scene"] = d["scene"].flatten()
        # The critic reads whole worlds (its relational form attends over the agents of one world),
        # so its minibatches are sets of (t, b) with all N agents.
        critic_x = self.critic_input(*self.critic_state(d["obs"].flatten(0, 1), d["state"].flatten(0, 1)))  # once
        topology = d["topology"].flatten(0, 1) if "topology" in d else None
        worlds = T * B
        sums: dict[str, float] = {}
        count = 0
        for _ in range(c.ppo_epochs):
            order = torch.randperm(worlds, generator=self.generator, device=self.device)
            for rows in order.chunk(c.num_minibatches):
                idx = (rows[:, None] * N + torch.arange(N, device=self.device)).flatten()  # the rows' agents
                dist = self.actor.distribution(flat["actor_input"][idx])
                actor_loss, stats = clipped_surrogate(
                    dist,
                    flat["raw_action"][idx],
                    flat["log_prob"][idx],
                    flat["advantage"][idx],
                    c.clip_eps,
                    c.entropy_coef,
                )
                if self.updates >= c.critic_warmup_updates:
                    actor_grad = optimizer_step(self.actor_optim, actor_loss, self.actor.parameters(), c.max_grad_norm)
                else:  # the critic's warm-up: the actor is held
                    actor_grad = 0.0
                values, batch_extras = self.critic_forward(critic_x[rows], None if topology is None else topology[rows])
                batch = {k: flat[k][idx] for k in ("target", "old_value", "scene") if k in flat}
                critic_loss, critic_stats = self.critic_loss(
                    values.reshape(-1, C), batch, {k: v.flatten(0, 1) for k, v in batch_extras.items()}
                )
                critic_grad = optimizer_step(self.critic_optim, critic_loss, self.critic.parameters(), c.max_grad_norm)
                for key, value in {
                    "actor_loss": actor_loss.item(),
                    "value_loss": critic_loss.item(),
                    "actor_grad_norm": actor_grad,
                    "critic_grad_norm": critic_grad,
                    **{k: v.item() for k, v in {**stats, **critic_stats}.items()},
                }.items():
                    sums[key] = sums.get(key, 0.0) + value
                count += 1
        self.rollout.clear()
        self.updates += 1
        metrics = {key: total / count for key, total in sums.items()}
        metrics["action_std"] = self.actor.log_std.exp().mean().item()
        metrics["value_target_mean"] = returns.mean().item()
        return metrics

    # ------------------------------------------------------------------------ checkpoints

    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "rollout": self.rollout.state_dict(), "progress": self.progress}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        self.rollout.load_state_dict(state["rollout"], self.device)
        self.progress = state["progress"]
        self._behaviour = None
