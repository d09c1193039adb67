"""MASAC: multi-agent soft actor-critic with centralised twin critics.

Haarnoja, Zhou, Abbeel, Levine. "Soft Actor-Critic: Off-Policy Maximum Entropy Deep Reinforcement
Learning with a Stochastic Actor." ICML 2018 (arXiv 1801.01290), and Haarnoja, Zhou, Hartikainen,
Tucker, Ha, Tan, Kumar, Zhu, Gupta, Abbeel, Levine. "Soft Actor-Critic Algorithms and
Applications." arXiv 1812.05905 (2018): twin soft Q-functions, a squashed-Gaussian actor trained
with the reparameterisation trick, and automatic entropy tuning toward H_bar = -|A|.

The multi-agent form is MADDPG's centralised critic with soft actors: the "MADDPG+SAC" baseline of
Iqbal & Sha, "Actor-Attention-Critic for Multi-Agent Reinforcement Learning" (ICML 2019, §5),
with SAC's clipped double-Q and learned temperature. Agent i's critic Q_i(x, a_1, ..., a_N) sees
the global state and the joint action; its actor pi(a_i | o_i) sees its own observation.

Choices (shared with MADDPG / MATD3, docs/algorithms-core.md):
- One actor for all agents, input [o_i, e_i] (one-hot of i); one centralised critic ensemble of
  two members (the twin critics, one batched call), input [x, a_1..a_N, e_i], one row per agent.
- In the actor loss, agent i's action is the reparameterised sample and the other agents' actions
  come from the buffer (MADDPG's policy gradient, Lowe et al. 2017, §4.1).
- The soft value of agent i's target uses agent i's own entropy term, -alpha log pi(a'_i | o'_i)
  (each agent maximises its own reward plus its own policy's entropy).
- One temperature alpha for all agents: the actor is shared, and so is its entropy target, -|A|
  per agent.
- Bootstrapping stops only at termination.
"""

from __future__ import annotations

from typing import ClassVar

import torch
from pydantic import Field

from samarl.algos.core.agents import append_agent_id, centralised_critic_input, joint_actions, joint_actions_with_own
from samarl.algos.core.base import OffPolicyAlgorithm, frozen, optimizer_step
from samarl.algos.core.config import OffPolicyConfig
from samarl.algos.core.entropy import EntropyTemperature, soft_actor_critic_step
from samarl.algos.core.networks import EnsembleMLP, TanhGaussianPolicy
from samarl.algos.core.replay import TransitionBatch
from samarl.algos.core.seeding import seeded_init
from samarl.algos.core.targets import make_target, soft_update
from samarl.env.spec import EnvSpec

# ---------------------------------------------------------------------------- configuration


class MASACConfig(OffPolicyConfig):
    initial_alpha: float = Field(0.1, gt=0.0, description="entropy temperature before tuning")
    alpha_lr: float = Field(1e-3, gt=0.0, description="Adam learning rate of log alpha")
    target_entropy: float | None = Field(None, description="H_bar per agent; None: -act_dim (Haarnoja et al. 2018b)")


# ---------------------------------------------------------------------------- the algorithm


class MASAC(OffPolicyAlgorithm):
    name: ClassVar[str] = "masac"
    config_class: ClassVar[type[MASACConfig]] = MASACConfig
    checkpointed = ("actor", "critic", "critic_target", "temperature", "actor_optim", "critic_optim", "alpha_optim")
    config: MASACConfig

    def __init__(
        self, spec: EnvSpec, config: MASACConfig, *, device: torch.device | str = "cpu", seed: int = 0
    ) -> None:
        super().__init__(spec, config, device=device, seed=seed)
        n, o, s, a = spec.n_agents, spec.obs_dim, spec.state_dim, spec.act_dim
        c = config
        with seeded_init(self.init_seed):
            # pi(a_i | o_i, e_i): [B, N, O + N] -> a [B, N, A], log pi [B, N]
            self.actor = TanhGaussianPolicy(o + n, a, c.hidden, c.activation, c.layer_norm).to(self.device)
            # Q_k(x, a_1..a_N, e_i), k = 1, 2: [B, N, S + N*A + N] -> [2, B, N, 1]
            self.critic = EnsembleMLP(2, s + n * a + n, 1, c.hidden, c.activation, c.layer_norm).to(self.device)
        self.critic_target = make_target(self.critic)
        target_entropy = -float(a) if c.target_entropy is None else c.target_entropy
        self.temperature = EntropyTemperature(c.initial_alpha, target_entropy).to(self.device)
        self.actor_optim = torch.optim.Adam(self.actor.parameters(), lr=c.actor_lr)
        self.critic_optim = torch.optim.Adam(self.critic.parameters(), lr=c.critic_lr)
        self.alpha_optim = torch.optim.Adam(self.temperature.parameters(), lr=c.alpha_lr)

    # ------------------------------------------------------------------------ networks as math

    def policy(
        self, obs: torch.Tensor, deterministic: bool = False, eps: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """a_i = tanh(mu + sigma eps) ~ pi(. | o_i, e_i) for every agent: obs [B, N, O] ->
        (actions [B, N, A], log pi [B, N]); deterministic gives tanh(mu)."""
        return self.actor(append_agent_id(obs), self.generator, deterministic, eps)

    def q_values(self, critic: EnsembleMLP, state: torch.Tensor, joint: torch.Tensor) -> torch.Tensor:
        """Q_k(x, joint_i, e_i) for both members: state [B, S], joint [B, N, N*A] -> [2, B, N]."""
        return critic.forward_shared(centralised_critic_input(state, joint)).squeeze(-1)

    # ------------------------------------------------------------------------ acting

    @torch.no_grad()
    def act(self, obs: torch.Tensor, state: torch.Tensor | None, *, deterministic: bool) -> torch.Tensor:
        """obs [B, N, O] -> a [B, N, A]: a sample of pi when exploring, tanh(mu) when not."""
        obs = self.actor_obs(obs.to(self.device))
        return self.policy(obs, deterministic, None if deterministic else self.exploration_eps(obs))[0]

    # ------------------------------------------------------------------------ losses (paper order)

    @torch.no_grad()
    def td_target(self, batch: TransitionBatch) -> torch.Tensor:
        """y_i = r_i + gamma (1 - terminated) [ min_k Q'_k(x', a') - alpha log pi(a'_i | o'_i) ],
        a'_j ~ pi(. | o'_j) for every agent: the soft Bellman backup with the clipped double-Q of
        the target critics (Haarnoja et al. 2018b, §4.2 and §6; Fujimoto et al. 2018). [B, N]"""
        next_actions, next_log_prob = self.policy(batch.next_obs)  # [B, N, A], [B, N]
        q_next = self.q_values(self.critic_target, batch.next_state, joint_actions(next_actions)).min(dim=0).values
        soft_value = q_next - self.temperature.alpha * next_log_prob  # [B, N]
        return batch.reward + self.bootstrap_discount(batch) * soft_value

    def critic_loss(self, batch: TransitionBatch) -> tuple[torch.Tensor, torch.Tensor]:
        """J_Q = sum_k E[ 1/2 (Q_k(x, a) - y_i)^2 ]  (Haarnoja et al. 2018b, §4.2); written as
        the mean square, summed over the twin critics. Returns (loss, Q [2, B, N])."""
        y = self.td_target(batch)  # [B, N]
        q = self.q_values(self.critic, batch.state, joint_actions(batch.actions))  # [2, B, N]
        return ((q - y) ** 2).mean(dim=(1, 2)).sum(), q

    def actor_loss(self, batch: TransitionBatch) -> tuple[torch.Tensor, torch.Tensor]:
        """J_pi = E[ alpha log pi(a~_i | o_i) - min_k Q_k(x, a_1, ..., a~_i, ..., a_N) ],
        a~_i = tanh(mu(o_i) + sigma(o_i) eps) (reparameterised; Haarnoja et al. 2018b, §4.2,
        with the minimum of the twin critics, §6), the other agents' actions from the buffer.
        Returns (loss, log pi(a~_i | o_i) [B, N])."""
        own, log_prob = self.policy(batch.obs)  # [B, N, A], [B, N]
        with frozen(self.critic):
            q = self.q_values(self.critic, batch.state, joint_actions_with_own(batch.actions, own)).min(dim=0).values
        return (self.temperature.alpha.detach() * log_prob - q).mean(), log_prob

    def temperature_loss(self, log_prob: torch.Tensor) -> torch.Tensor:
        """J(alpha) = E[ -alpha (log pi(a~_i | o_i) + H_bar) ], H_bar = -|A|  (Haarnoja et al. 2018b, eq. (18))."""
        return self.temperature.loss(log_prob)

    # ------------------------------------------------------------------------ update

    def update(self) -> dict[str, float]:
        """One step of SAC's Algorithm 1 (Haarnoja et al. 2018b): critics, actor, temperature, targets."""
        batch = self.sample()
        metrics, log_prob = soft_actor_critic_step(self, batch)  # critic step, then actor step
        alpha_loss = self.temperature_loss(log_prob)
        optimizer_step(self.alpha_optim, alpha_loss, self.temperature.parameters(), None)
        metrics["alpha"] = self.temperature.alpha.item()
        metrics["alpha_loss"] = alpha_loss.item()
        # theta' <- tau theta + (1 - tau) theta'   (Haarnoja et al. 2018b, Algorithm 1)
        soft_update(self.critic_target, self.critic, self.config.tau)
        self.updates += 1
        return metrics
