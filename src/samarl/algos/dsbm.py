"""DSBM: Dynamic-Switching-Based MARL, as interpreted here.

Wang, Lin, Han, Zhu, Li, Wang, Ma. "Multi-AUV Cooperative Underwater Multi-Target Tracking Based
on Dynamic-Switching-enabled Multi-Agent Reinforcement Learning." arXiv 2404.13654 (2024).

What the paper states (its abstract): a hierarchical software-defined multi-AUV reinforcement
learning architecture (HSARL: the swarm as an ad-hoc network under centralised, SDN-style
management); a "Dynamic-Switching" mechanism made of "Dynamic-Switching Attention" and
"Dynamic-Switching Resampling", which speed up convergence and keep the learner from getting
stuck in a local optimum; and reward reshaping that speeds up convergence in the early phase.
It gives no formulas we could follow, so each mechanism below is an interpretation, chosen to be
the plainest standard method that fits the description (docs/baselines.md gives the reasons).

Base learner: MAAC (maac.py): soft tanh-Gaussian actors, a centralised critic attending over the
agents' encoded (o_j, a_j), target networks for critic and actor. DSBM adds:

1. **Dynamic-switching attention** (`SwitchingAttentionCritic`). HSARL's hierarchy read as two
   levels of the critic's view of the swarm. The same attention heads are read through two masks,
       x_i^local  = Attn(e; topology)     what i's network neighbours report (ad-hoc network level)
       x_i^global = Attn(e; all agents)   what the central controller sees (SDN control level)
   and a learned per-agent switch picks between them:
       s_i = sigmoid(w_s . [e_i, x_i^local, x_i^global] + b_s),
       x_i = s_i x_i^global + (1 - s_i) x_i^local,     Q_i = f([e_i, x_i]).
   The switch is soft (differentiable). On a fully connected task both views are the same.
2. **Dynamic-switching resampling** (`SwitchingResampler`). Replay switches between uniform
   sampling and TD-error-prioritised sampling (Schaul, Quan, Antonoglou, Silver 2016,
   proportional variant: P(j) = p_j^a / sum_k p_k^a, p_j = mean_i |delta_{j,i}| + eps, importance
   weights w_j = (n P(j))^(-b) / max_k w_k) by learning progress: every `progress_window`
   recorded transitions the window's mean reward R_k is compared with the previous window's;
   a relative gain (R_k - R_{k-1}) / |R_{k-1}| below `min_progress` (stagnation: the local optimum
   the paper guards against) turns prioritised replay on, a larger gain turns it off. Priorities
   are refreshed with every batch's TD errors in both modes, so they are current at a switch.
3. **Early-phase reward reshaping** (`EarlyRewardShaping`). Potential-based shaping (Ng, Harada,
   Russell 1999) with a weight that falls to zero:
       r~_i = r_i + lambda(t) [ gamma (1 - terminated) Phi_i(s') - Phi_i(s) ],
       lambda(t) = lambda_0 max(0, 1 - t / T),
   t the environment steps recorded, T = `shaping_steps`. The potential is the reward level of a
   state, Phi_i(s_t) = r_{i,t-1}, the reward agent i received on arriving at s_t (0 at the first
   state of an episode), so the shaping pays for raising one's reward from one step to the next.
   Shaping is applied when a batch is drawn (old rows are re-read with the current lambda), so
   after the early phase every update sees exactly the environment's reward. Where the reward is
   a function of the arrival state (MPE; the tracking reward up to its smoothness term) Phi is a
   true potential and the optimal policy is unchanged even while lambda > 0.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import torch
from pydantic import Field
from torch import nn

from samarl.algos.core.replay import ReplayBuffer, TransitionBatch
from samarl.algos.maac import MAAC, AttentionCritic, MAACConfig
from samarl.env.spec import EnvSpec, StepResult

# ---------------------------------------------------------------------------- configuration


class DSBMConfig(MAACConfig):
    # 2. dynamic-switching resampling
    priority_exponent: float = Field(0.6, ge=0.0, description="a: P(j) proportional to p_j^a (Schaul et al. 2016)")
    importance_exponent: float = Field(0.4, ge=0.0, le=1.0, description="b of the importance weights (n P(j))^-b")
    priority_eps: float = Field(1e-3, gt=0.0, description="p_j = |delta_j| + eps: no row's chance is zero")
    progress_window: int = Field(20_000, ge=1, description="recorded env steps per learning-progress measurement")
    min_progress: float = Field(
        0.01, description="relative reward gain per window below which replay turns prioritised"
    )
    # 3. early-phase reward reshaping
    shaping_weight: float = Field(1.0, ge=0.0, description="lambda_0, the shaping weight at the start")
    shaping_steps: int = Field(50_000, ge=0, description="T: env steps over which lambda falls linearly to 0")
    # The resampler and the shaping keep a table row per buffer row, filled as a step is recorded;
    # n-step rows reach the buffer n-1 steps later and span several potentials: not written.
    n_step: int = Field(1, ge=1, le=1, description="one-step targets only (n-step returns are not built for DSBM)")


# ---------------------------------------------------------------------------- 1. dynamic-switching attention


class SwitchingAttentionCritic(AttentionCritic):
    """MAAC's critic whose message switches between the topology-masked and the all-agent view."""

    def __init__(self, spec: EnvSpec, config: DSBMConfig) -> None:
        super().__init__(spec, config)
        self.switch = nn.Linear(3 * config.embed_dim, 1)  # s_i = sigmoid(w_s . [e_i, x_local, x_global] + b_s)

    def views(
        self, own: torch.Tensor, others: torch.Tensor | None, topology: torch.Tensor | None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(x^local, x^global [B, N, D], s [B, N, 1]). Both views are one attention call over a
        doubled batch: the first half masked by the topology, the second by nobody. Without a
        topology (a task without a network) both views are the all-agent one."""
        b, n = own.shape[0], own.shape[1]
        everyone = torch.ones((b, n, n), dtype=torch.bool, device=own.device)
        masks = torch.cat([everyone if topology is None else topology, everyone])  # [2B, N, N]
        both = super().message(torch.cat([own, own]), None if others is None else torch.cat([others, others]), masks)
        local, overall = both[:b], both[b:]
        s = torch.sigmoid(self.switch(torch.cat([own, local, overall], dim=-1)))
        return local, overall, s

    def message(self, own: torch.Tensor, others: torch.Tensor | None, topology: torch.Tensor | None) -> torch.Tensor:
        """x_i = s_i x_i^global + (1 - s_i) x_i^local: [B, N, D]."""
        local, overall, s = self.views(own, others, topology)
        return s * overall + (1.0 - s) * local

    @torch.no_grad()
    def switch_weights(self, obs: torch.Tensor, actions: torch.Tensor, topology: torch.Tensor | None) -> torch.Tensor:
        """s_i [B, N]: how much of agent i's message comes from the global view."""
        return self.views(self.encode(obs, actions), None, topology)[2].squeeze(-1)


# ---------------------------------------------------------------------------- 2. dynamic-switching resampling


@dataclasses.dataclass
class WeightedBatch(TransitionBatch):
    weight: torch.Tensor  # [b] importance-sampling weights; 1 under uniform replay


class SwitchingResampler:
    """Per-row priorities beside the replay buffer, and the uniform / prioritised switch."""

    def __init__(self, capacity: int, device: torch.device, config: DSBMConfig) -> None:
        self.config = config
        self.priority = torch.zeros(capacity, device=device)  # p_j of every row
        self.max_priority = 1.0  # new rows get the largest priority seen (Schaul et al. 2016, Alg. 1)
        self.prioritised = False
        self.rows_written = 0
        self.window_reward, self.window_steps = 0.0, 0  # sum of per-step mean rewards in this window
        self.previous_window_mean: float | None = None

    def add(self, rows: torch.Tensor, reward: torch.Tensor) -> None:
        """New rows [B] with their rewards [B, N]: maximal priority, and the progress bookkeeping."""
        self.priority[rows] = self.max_priority
        self.rows_written += rows.numel()
        self.window_reward += float(reward.mean(dim=1).sum())
        self.window_steps += rows.numel()
        if self.window_steps >= self.config.progress_window:
            self.measure_progress()

    def measure_progress(self) -> None:
        """Close the window: switch to prioritised replay when the relative reward gain over the
        previous window is below `min_progress`, to uniform replay otherwise."""
        mean = self.window_reward / self.window_steps
        if self.previous_window_mean is not None:
            previous = self.previous_window_mean
            progress = (mean - previous) / max(abs(previous), 1e-8)
            self.prioritised = progress < self.config.min_progress
        self.previous_window_mean = mean
        self.window_reward, self.window_steps = 0.0, 0

    def draw(
        self, buffer: ReplayBuffer, batch_size: int, generator: torch.Generator
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Rows [b] and their importance weights [b]."""
        if not self.prioritised:
            index = buffer.sample_indices(batch_size, generator)
            return index, torch.ones(batch_size, device=index.device)
        n = len(buffer)
        scaled = self.priority[:n] ** self.config.priority_exponent  # p_j^a
        index = buffer.sample_indices(batch_size, generator, weights=scaled)
        prob = scaled / scaled.sum()  # P(j)
        b = self.config.importance_exponent
        # w_j = (n P(j))^-b / max_k (n P(k))^-b; the largest weight belongs to the least likely row.
        return index, (n * prob[index]) ** -b / (n * prob.min()) ** -b

    def update_priorities(self, index: torch.Tensor, td_abs: torch.Tensor) -> None:
        """p_j <- |delta_j| + eps for the rows just learned from (index [b], td_abs [b])."""
        self.priority[index] = td_abs + self.config.priority_eps
        self.max_priority = max(self.max_priority, float(self.priority[index].max()))

    def state_dict(self) -> dict[str, Any]:
        stored = min(self.rows_written, self.priority.shape[0])
        return {
            "priority": self.priority[:stored].cpu(),
            "max_priority": self.max_priority,
            "prioritised": self.prioritised,
            "rows_written": self.rows_written,
            "window": (self.window_reward, self.window_steps, self.previous_window_mean),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.priority.zero_()
        self.priority[: state["priority"].shape[0]] = state["priority"].to(self.priority.device)
        self.max_priority, self.prioritised = state["max_priority"], state["prioritised"]
        self.rows_written = state["rows_written"]
        self.window_reward, self.window_steps, self.previous_window_mean = state["window"]


# ---------------------------------------------------------------------------- 3. early-phase reward reshaping


class EarlyRewardShaping:
    """Phi_i(s), Phi_i(s') of every row, and the decaying weight lambda(t)."""

    def __init__(self, capacity: int, n_agents: int, device: torch.device, config: DSBMConfig) -> None:
        self.config = config
        self.potential = torch.zeros(capacity, n_agents, device=device)  # Phi_i(s) = r_{i,t-1}
        self.next_potential = torch.zeros(capacity, n_agents, device=device)  # Phi_i(s') = r_{i,t}
        self.env_steps = 0

    def add(self, rows: torch.Tensor, before: StepResult, after: StepResult) -> None:
        device = self.potential.device
        # `before.reward` is the reward of arriving at `before`; a first state (after a reset) has none.
        self.potential[rows] = before.reward.to(device).masked_fill(before.done.to(device)[:, None], 0.0)
        self.next_potential[rows] = after.reward.to(device)
        self.env_steps += rows.numel()

    def weight(self) -> float:
        """lambda(t) = lambda_0 max(0, 1 - t / T)."""
        c = self.config
        if c.shaping_steps == 0:
            return 0.0
        return c.shaping_weight * max(0.0, 1.0 - self.env_steps / c.shaping_steps)

    def reshape(self, batch: TransitionBatch, gamma: float) -> torch.Tensor:
        """r~_i = r_i + lambda [gamma (1 - terminated) Phi_i(s') - Phi_i(s)]   (Ng et al. 1999). [b, N]"""
        lam = self.weight()
        if lam == 0.0:
            return batch.reward
        not_terminal = (~batch.terminated).float()[:, None]  # Phi(terminal state) = 0
        shaping = gamma * not_terminal * self.next_potential[batch.index] - self.potential[batch.index]
        return batch.reward + lam * shaping

    def state_dict(self) -> dict[str, Any]:
        stored = min(self.env_steps, self.potential.shape[0])
        return {
            "potential": self.potential[:stored].cpu(),
            "next_potential": self.next_potential[:stored].cpu(),
            "env_steps": self.env_steps,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for name in ("potential", "next_potential"):
            t, saved = getattr(self, name), state[name]
            t.zero_()
            t[: saved.shape[0]] = saved.to(t.device)
        self.env_steps = state["env_steps"]


# ---------------------------------------------------------------------------- the algorithm


class DSBM(MAAC):
    name: ClassVar[str] = "dsbm"
    config_class: ClassVar[type[DSBMConfig]] = DSBMConfig
    checkpointed = MAAC.checkpointed + ("resampler", "shaping")
    config: DSBMConfig

    def __init__(self, spec: EnvSpec, config: DSBMConfig, *, device: torch.device | str = "cpu", seed: int = 0) -> None:
        super().__init__(spec, config, device=device, seed=seed)
        self.resampler = SwitchingResampler(config.buffer_size, self.device, config)
        self.shaping = EarlyRewardShaping(config.buffer_size, spec.n_agents, self.device, config)

    def make_critic(self) -> SwitchingAttentionCritic:
        return SwitchingAttentionCritic(self.spec, self.config)

    def record(self, before: StepResult, actions: torch.Tensor, after: StepResult) -> None:
        # The rows the buffer writes next: (ptr + k) % capacity (replay.py).
        rows = (self.buffer.ptr + torch.arange(before.obs.shape[0], device=self.device)) % self.buffer.capacity
        super().record(before, actions, after)
        self.resampler.add(rows, after.reward.to(self.device))
        self.shaping.add(rows, before, after)

    def sample(self) -> WeightedBatch:
        """(2) rows drawn uniformly or by priority, with their importance weights; (3) the reward
        reshaped with the current lambda."""
        index, weight = self.resampler.draw(self.buffer, self.config.batch_size, self.generator)
        batch = self.normalized(self.buffer.gather(index))
        fields = {**vars(batch), "reward": self.shaping.reshape(batch, self.config.gamma)}
        return WeightedBatch(**fields, weight=weight)

    def critic_loss(self, batch: WeightedBatch) -> tuple[torch.Tensor, torch.Tensor]:
        """L_Q = E_j[ w_j mean_i delta_{j,i}^2 ], importance-weighted (Schaul et al. 2016, Alg. 1);
        the batch's priorities are refreshed with its |delta|. Returns (loss, Q [b, N])."""
        delta, q = self.td_errors(batch)  # [b, N]
        self.resampler.update_priorities(batch.index, delta.detach().abs().mean(dim=1))
        return (batch.weight[:, None] * delta**2).mean(), q

    def update(self) -> dict[str, float]:
        metrics = super().update()
        metrics["prioritised"] = float(self.resampler.prioritised)
        metrics["shaping_weight"] = self.shaping.weight()
        return metrics
