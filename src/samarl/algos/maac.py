"""MAAC: Multi-Actor-Attention-Critic, for continuous actions.

Iqbal, Sha. "Actor-Attention-Critic for Multi-Agent Reinforcement Learning." ICML 2019
(arXiv 1810.02912). Soft actors pi(a_i | o_i) and a centralised critic in which agent i attends
to the other agents' encoded (o_j, a_j):

    Q_i(o, a) = f([e_i, x_i]),    e_i = g(o_i, a_i)                                      (§3.2)
    x_i = sum_{j != i} alpha_ij v_j,    v_j = W_v e_j,
    alpha_ij = softmax_j( (W_q e_i) . (W_k e_j) / sqrt(d) )      over the j that i hears,

multi-head (the heads' messages concatenated), with the attention weights shared by all agents.
The critic regresses on a soft target with target networks for critic and policies:

    y_i = r_i + gamma (1 - d) [ Q'_i(o', a') - alpha log pi'(a'_i | o'_i) ],   a' ~ pi'(o')   (§3.3)

Adaptations, each for a reason (docs/baselines.md):
- **Continuous actions.** The paper's actions are discrete and its policy gradient uses the
  likelihood ratio with a counterfactual multi-agent baseline (§3.4),
  b(o, a_\\i) = E_{a_i ~ pi_i}[Q_i(o, (a_i, a_\\i))]. Here pi is a tanh-Gaussian and the
  gradient is the reparameterised one, grad E[alpha log pi(a~_i | o_i) - Q_i(o, a~)] with a~ ~ pi(o) for
  every agent: Q(o, a) with the policy's reparameterised action instead of the expectation over
  discrete actions. The baseline is not implemented: it does not depend on a~_i, so under the
  reparameterised (pathwise) gradient it contributes nothing; it only reduces the variance of
  the likelihood-ratio estimator.
- **Own gradient only.** As in the paper, agent i's update differentiates Q_i through a_i alone;
  the other agents' sampled actions enter as constants (the attention reads their keys and
  values from a detached copy: `RelationalEncoder`'s `context`).
- **Topology.** Agent i attends only to the agents it hears (`topology[b, i, j]`, docs/communication.md), never
  to itself; with nobody heard x_i = 0. On a fully connected task this is the paper's critic.
- **Parameter sharing.** One encoder g, one value head f and one actor for all agents, each with
  the one-hot of i appended to its input (the paper shares the attention and keeps per-agent
  encoders and heads; our agents are interchangeable, docs/algorithms-core.md).
- **Temperature.** A fixed alpha (the paper: 1 / reward scale, reward scale 100). The paper's
  target and policy losses are otherwise as written above; gamma multiplies the entropy term too.
- **Not implemented**: the authors' code adds 1e-3 * mean(attention logits^2) to the critic loss
  and a logit penalty to the discrete policy, and batch-normalises critic inputs; none is in the
  paper's text. The encoder value nonlinearity h(V e_j) of the paper is linear here (W_v, then
  the output projection W_o); the value head f is an MLP.
- Bootstrapping stops only at termination.
"""

from __future__ import annotations

from typing import ClassVar

import torch
from pydantic import Field, model_validator
from torch import nn

from samarl.algos.core.agents import append_agent_id
from samarl.algos.core.base import OffPolicyAlgorithm, frozen
from samarl.algos.core.config import OffPolicyConfig
from samarl.algos.core.entropy import soft_actor_critic_step
from samarl.algos.core.networks import MLP, RelationalEncoder, TanhGaussianPolicy, activation_module
from samarl.algos.core.replay import TransitionBatch
from samarl.algos.core.seeding import seeded_init
from samarl.algos.core.targets import make_target, soft_update
from samarl.env.spec import EnvSpec

# ---------------------------------------------------------------------------- configuration


class MAACConfig(OffPolicyConfig):
    alpha: float = Field(0.01, gt=0.0, description="entropy temperature (the paper: 1 / reward scale)")
    embed_dim: int = Field(64, ge=1, description="width of e_i = g(o_i, a_i) and of the attention")
    n_heads: int = Field(4, ge=1, description="attention heads")
    head_hidden: tuple[int, ...] = Field((64,), min_length=1, description="hidden widths of the value head f")

    @model_validator(mode="after")
    def _check(self) -> "MAACConfig":
        if self.embed_dim % self.n_heads:
            raise ValueError(f"embed_dim={self.embed_dim} must be divisible by n_heads={self.n_heads}")
        return self


# ---------------------------------------------------------------------------- the critic


class AttentionCritic(nn.Module):
    """Q_i(o, a) = f([e_i, x_i]) for every agent of a batch (Iqbal & Sha 2019, §3.2).

    obs [B, N, O], actions [B, N, A], topology [B, N, N] -> Q [B, N].
    """

    def __init__(self, spec: EnvSpec, config: MAACConfig) -> None:
        super().__init__()
        n, o, a, d = spec.n_agents, spec.obs_dim, spec.act_dim, config.embed_dim
        # g: a one-layer embedding of (o_i, a_i, e_i), as in the paper.
        self.encoder = nn.Sequential(nn.Linear(o + a + n, d), activation_module(config.activation))
        # Shared multi-head attention over the other agents (include_self=False).
        self.attention = RelationalEncoder(d, config.n_heads, include_self=False)
        # f: [e_i, x_i] -> Q_i
        self.head = MLP(2 * d, 1, config.head_hidden, config.activation)

    def encode(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """e_i = g(o_i, a_i, e_i): [B, N, O], [B, N, A] -> [B, N, D]."""
        return self.encoder(append_agent_id(torch.cat([obs, actions], dim=-1)))

    def message(self, own: torch.Tensor, others: torch.Tensor | None, topology: torch.Tensor | None) -> torch.Tensor:
        """x_i = sum_{j != i, i hears j} alpha_ij W_v e_j: queries from `own` [B, N, D], keys and
        values from `others` (default `own`); every j without a topology. Returns [B, N, D]."""
        return self.attention(own[None], topology, context=None if others is None else others[None])[0]

    def forward(
        self,
        obs: torch.Tensor,
        actions: torch.Tensor,
        topology: torch.Tensor | None,
        others_actions: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Q_i(o, a) [B, N]. With `others_actions`, agent i's own term uses `actions` and the
        attention reads agent j's keys and values from (o_j, others_actions_j)."""
        own = self.encode(obs, actions)  # [B, N, D]
        others = None if others_actions is None else self.encode(obs, others_actions)
        x = self.message(own, others, topology)  # [B, N, D]
        return self.head(torch.cat([own, x], dim=-1)).squeeze(-1)


# ---------------------------------------------------------------------------- the algorithm


class MAAC(OffPolicyAlgorithm):
    name: ClassVar[str] = "maac"
    config_class: ClassVar[type[MAACConfig]] = MAACConfig
    checkpointed = ("actor", "critic", "actor_target", "critic_target", "actor_optim", "critic_optim")
    reads_extras: ClassVar[tuple[str, ...]] = ("topology",)  # without it, every agent hears every agent
    config: MAACConfig

    def __init__(self, spec: EnvSpec, config: MAACConfig, *, device: torch.device | str = "cpu", seed: int = 0) -> None:
        super().__init__(spec, config, device=device, seed=seed)
        n, o, a = spec.n_agents, spec.obs_dim, spec.act_dim
        c = config
        with seeded_init(self.init_seed):
            # pi(a_i | o_i, e_i): [B, N, O + N] -> a [B, N, A], log pi [B, N]
            self.actor = TanhGaussianPolicy(o + n, a, c.hidden, c.activation, c.layer_norm).to(self.device)
            self.critic = self.make_critic().to(self.device)
        self.actor_target = make_target(self.actor)
        self.critic_target = make_target(self.critic)
        self.actor_optim = torch.optim.Adam(self.actor.parameters(), lr=c.actor_lr)
        self.critic_optim = torch.optim.Adam(self.critic.parameters(), lr=c.critic_lr)

    def make_critic(self) -> AttentionCritic:
        return AttentionCritic(self.spec, self.config)

    # ------------------------------------------------------------------------ networks as math

    def policy(
        self, actor: TanhGaussianPolicy, obs: torch.Tensor, deterministic: bool = False, eps: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """a_i ~ pi(. | o_i, e_i) for every agent: obs [B, N, O] -> (a [B, N, A], log pi [B, N])."""
        return actor(append_agent_id(obs), self.generator, deterministic, eps)

    # ------------------------------------------------------------------------ acting

    @torch.no_grad()
    def act(self, obs: torch.Tensor, state: torch.Tensor | None, *, deterministic: bool) -> torch.Tensor:
        """obs [B, N, O] -> a [B, N, A]: a sample of pi when exploring, tanh(mu) when not."""
        obs = self.actor_obs(obs.to(self.device))
        return self.policy(self.actor, obs, deterministic, None if deterministic else self.exploration_eps(obs))[0]

    # ------------------------------------------------------------------------ losses (paper order)

    @torch.no_grad()
    def td_target(self, batch: TransitionBatch) -> torch.Tensor:
        """y_i = r_i + gamma (1 - terminated) [ Q'_i(o', a') - alpha log pi'(a'_i | o'_i) ],
        a'_j ~ pi'(. | o'_j), target critic and target policy (Iqbal & Sha 2019, §3.3). [B, N]"""
        next_actions, next_log_prob = self.policy(self.actor_target, batch.next_obs)  # [B, N, A], [B, N]
        q_next = self.critic_target(batch.next_obs, next_actions, batch.extras.get("next_topology"))  # [B, N]
        return batch.reward + self.bootstrap_discount(batch) * (q_next - self.config.alpha * next_log_prob)

    def td_errors(self, batch: TransitionBatch) -> tuple[torch.Tensor, torch.Tensor]:
        """delta_i = Q_i(o, a) - y_i on the buffer's actions. Returns (delta [B, N], Q [B, N])."""
        q = self.critic(batch.obs, batch.actions, batch.extras.get("topology"))  # [B, N]
        return q - self.td_target(batch), q

    def critic_loss(self, batch: TransitionBatch) -> tuple[torch.Tensor, torch.Tensor]:
        """L_Q = sum_i E[(Q_i(o, a) - y_i)^2]  (Iqbal & Sha 2019, §3.3), averaged over agents.
        Returns (loss, Q [B, N])."""
        delta, q = self.td_errors(batch)
        return (delta**2).mean(), q

    def actor_loss(self, batch: TransitionBatch) -> tuple[torch.Tensor, torch.Tensor]:
        """L_pi = E_{o ~ D, a~ ~ pi(o)}[ alpha log pi(a~_i | o_i) - Q_i(o, a~) ], every agent's
        action sampled from the current policy, the gradient through a~_i only: the
        reparameterised form of the paper's policy gradient (§3.3-3.4; the baseline drops out, see
        the module docstring). Returns (loss, log pi(a~_i | o_i) [B, N])."""
        actions, log_prob = self.policy(self.actor, batch.obs)  # [B, N, A], [B, N]
        with frozen(self.critic):
            q = self.critic(batch.obs, actions, batch.extras.get("topology"), others_actions=actions.detach())  # [B, N]
        return (self.config.alpha * log_prob - q).mean(), log_prob

    # ------------------------------------------------------------------------ update

    def update(self) -> dict[str, float]:
        """One step of the paper's Algorithm 1: critic, policies, then both targets."""
        tau = self.config.tau
        batch = self.sample()
        metrics, _ = soft_actor_critic_step(self, batch)  # critic step, then policy step
        # psi' <- tau psi + (1 - tau) psi',  theta' <- tau theta + (1 - tau) theta'   (Algorithm 1)
        soft_update(self.critic_target, self.critic, tau)
        soft_update(self.actor_target, self.actor, tau)
        self.updates += 1
        return metrics
