"""MADDPG: Multi-Agent Deep Deterministic Policy Gradient.

Lowe, Wu, Tamar, Harb, Abbeel, Mordatch. "Multi-Agent Actor-Critic for Mixed
Cooperative-Competitive Environments." NeurIPS 2017 (arXiv 1706.02275).

Centralised training, decentralised execution: each agent i acts with a deterministic policy
mu_i(o_i) of its own observation; its critic Q_i(x, a_1, ..., a_N) sees the global state x and
every agent's action.

Choices made here (docs/algorithms-core.md):
- The actor is shared by all agents (the agents of our tasks are interchangeable); agent i's
  input is its observation with the one-hot of i appended, mu(o_i, e_i). So is the critic:
  Q_i(x, a) = Q(x, a_1..a_N, e_i), one network with one output per agent row. All agents are
  rows of one batch; there is no loop over agents.
- x is the environment's global state (the paper concatenates all observations, which is what
  MPE's state is).
- Exploration: a = clip(mu(o) + sigma * eps, -1, 1), eps ~ N(0, I) (Gaussian, as in TD3;
  the paper used Gumbel-softmax for discrete actions).
- Bootstrapping stops only at termination; a truncated episode bootstraps from its last state.

The critic is an `EnsembleMLP` of `n_critics` members (1 here), so MATD3's twin critics reuse
every line of this file (see matd3.py).
"""

from __future__ import annotations

from typing import ClassVar

import torch
from pydantic import Field

from samarl.algos.core.agents import append_agent_id, centralised_critic_input, joint_actions, joint_actions_with_own
from samarl.algos.core.base import OffPolicyAlgorithm, frozen, optimizer_step
from samarl.algos.core.config import OffPolicyConfig
from samarl.algos.core.networks import DeterministicTanhPolicy, EnsembleMLP
from samarl.algos.core.replay import TransitionBatch
from samarl.algos.core.seeding import seeded_init
from samarl.algos.core.targets import make_target, soft_update
from samarl.env.spec import EnvSpec

# ---------------------------------------------------------------------------- configuration


class MADDPGConfig(OffPolicyConfig):
    exploration_noise: float = Field(0.1, ge=0.0, description="std of the Gaussian action noise")


# ---------------------------------------------------------------------------- the algorithm


class MADDPG(OffPolicyAlgorithm):
    name: ClassVar[str] = "maddpg"
    config_class: ClassVar[type[MADDPGConfig]] = MADDPGConfig
    checkpointed = ("actor", "critic", "actor_target", "critic_target", "actor_optim", "critic_optim")
    n_critics: ClassVar[int] = 1
    config: MADDPGConfig

    def __init__(
        self, spec: EnvSpec, config: MADDPGConfig, *, device: torch.device | str = "cpu", seed: int = 0
    ) -> None:
        super().__init__(spec, config, device=device, seed=seed)
        n, o, s, a = spec.n_agents, spec.obs_dim, spec.state_dim, spec.act_dim
        c = config
        with seeded_init(self.init_seed):
            # mu(o_i, e_i): [B, N, O + N] -> [B, N, A]
            self.actor = DeterministicTanhPolicy(o + n, a, c.hidden, c.activation, c.layer_norm).to(self.device)
            # Q_k(x, a_1..a_N, e_i), k = 1..n_critics: [B, N, S + N*A + N] -> [n_critics, B, N, 1]
            self.critic = EnsembleMLP(self.n_critics, s + n * a + n, 1, c.hidden, c.activation, c.layer_norm).to(
                self.device
            )
        self.actor_target = make_target(self.actor)
        self.critic_target = make_target(self.critic)
        self.actor_optim = torch.optim.Adam(self.actor.parameters(), lr=c.actor_lr)
        self.critic_optim = torch.optim.Adam(self.critic.parameters(), lr=c.critic_lr)

    # ------------------------------------------------------------------------ networks as math

    def policy(self, actor: DeterministicTanhPolicy, obs: torch.Tensor) -> torch.Tensor:
        """mu(o_i, e_i) for every agent: obs [B, N, O] -> actions [B, N, A]."""
        return actor(append_agent_id(obs))

    def q_values(
        self, critic: EnsembleMLP, state: torch.Tensor, joint: torch.Tensor, members: slice = slice(None)
    ) -> torch.Tensor:
        """Q_k(x, joint_i, e_i): state [B, S], joint [B, N, N*A] -> [K, B, N] (K members selected)."""
        return critic.forward_shared(centralised_critic_input(state, joint), members).squeeze(-1)

    # ------------------------------------------------------------------------ acting

    @torch.no_grad()
    def act(self, obs: torch.Tensor, state: torch.Tensor | None, *, deterministic: bool) -> torch.Tensor:
        """obs [B, N, O] -> a [B, N, A] = mu(o) (+ sigma eps when exploring), in [-1, 1]."""
        action = self.policy(self.actor, self.actor_obs(obs.to(self.device)))
        if deterministic:
            return action
        eps = self.action_noise.sample(action.shape)
        return (action + self.config.exploration_noise * eps).clamp(-1.0, 1.0)

    # ------------------------------------------------------------------------ losses (paper order)

    def target_actions(self, next_obs: torch.Tensor) -> torch.Tensor:
        """a'_j = mu'(o'_j), the target policy at the next observation: [B, N, A]."""
        return self.policy(self.actor_target, next_obs)

    def reduce_target_q(self, q_next: torch.Tensor) -> torch.Tensor:
        """[K, B, N] -> [B, N]; one critic here, so its value."""
        return q_next[0]

    @torch.no_grad()
    def td_target(self, batch: TransitionBatch) -> torch.Tensor:
        """y_i = r_i + gamma (1 - terminated) Q'_i(x', a'_1, ..., a'_N)     (Lowe et al. 2017, §4.1).
        Returns [B, N]."""
        next_joint = joint_actions(self.target_actions(batch.next_obs))  # [B, N, N*A]
        q_next = self.reduce_target_q(self.q_values(self.critic_target, batch.next_state, next_joint))  # [B, N]
        return batch.reward + self.bootstrap_discount(batch) * q_next

    def critic_loss(self, batch: TransitionBatch) -> tuple[torch.Tensor, torch.Tensor]:
        """L(theta_i) = E[(Q_i(x, a_1, ..., a_N) - y_i)^2]             (Lowe et al. 2017, §4.1),
        summed over the K critics (each has its own regression). Returns (loss, Q [K, B, N])."""
        y = self.td_target(batch)  # [B, N]
        q = self.q_values(self.critic, batch.state, joint_actions(batch.actions))  # [K, B, N]
        return ((q - y) ** 2).mean(dim=(1, 2)).sum(), q

    def actor_loss(self, batch: TransitionBatch) -> torch.Tensor:
        """grad J(mu_i) = E[ grad mu_i(o_i) grad_{a_i} Q_i(x, a_1, ..., a_i, ..., a_N) |_{a_i = mu_i(o_i)} ]
        (Lowe et al. 2017, §4.1): minimise -Q_1(x, a_1, ..., mu(o_i), ..., a_N), the other agents'
        actions from the buffer, averaged over agents and batch."""
        own = self.policy(self.actor, batch.obs)  # [B, N, A]
        with frozen(self.critic):
            q = self.q_values(self.critic, batch.state, joint_actions_with_own(batch.actions, own), slice(0, 1))
        return -q.mean()

    # ------------------------------------------------------------------------ update

    def actor_update_due(self) -> bool:
        """MADDPG updates the actor and the targets at every critic update."""
        return True

    def update(self) -> dict[str, float]:
        c = self.config
        batch = self.sample()
        critic_loss, q = self.critic_loss(batch)
        metrics = {
            "critic_loss": critic_loss.item(),
            "q_mean": q.mean().item(),
            "critic_grad_norm": optimizer_step(
                self.critic_optim, critic_loss, self.critic.parameters(), c.max_grad_norm
            ),
        }
        if self.actor_update_due():
            actor_loss = self.actor_loss(batch)
            metrics["actor_loss"] = actor_loss.item()
            metrics["actor_grad_norm"] = optimizer_step(
                self.actor_optim, actor_loss, self.actor.parameters(), c.max_grad_norm
            )
            # theta' <- tau theta + (1 - tau) theta'   (Lowe et al. 2017, Algorithm 1)
            soft_update(self.actor_target, self.actor, c.tau)
            soft_update(self.critic_target, self.critic, c.tau)
        self.updates += 1
        return metrics
