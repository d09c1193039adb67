"""MAPPO: Multi-Agent Proximal Policy Optimisation with a centralised value function.

Yu, Velu, Vinitsky, Gao, Wang, Bayen, Wu. "The Surprising Effectiveness of PPO in Cooperative
Multi-Agent Games." NeurIPS 2022 Datasets and Benchmarks (arXiv 2103.01955).
PPO: Schulman, Wolski, Dhariwal, Radford, Klimov. "Proximal Policy Optimization Algorithms."
arXiv 1707.06347, 2017. GAE: Schulman, Moritz, Levine, Jordan, Abbeel, ICLR 2016.

Centralised training, decentralised execution, on-policy, on the batched on-policy core
(`samarl.algos.core.onpolicy`: rollouts of T steps of B worlds, every agent a row, several epochs
of minibatches, the shared Gaussian actor on [o_i, e_i]). What MAPPO adds to the core:

- **A centralised value** V(x_i) on the "agent-specific global state" (the paper's suggestion 2),
  x_i = [x, o_i, e_i]; `value_input = "state"` gives the environment-provided state with the
  agent id, [x, e_i]. One value per agent, because agents' rewards differ.
- **Value normalisation** (the paper's suggestion 1, the core's `ValueNorm`) and the **clipped
  value loss** of the paper's appendix A, both on by default (`value_normalization`,
  `value_clip_eps`).
- One reward channel, the total reward.

The configuration file holds the tracking task's settings, the same core settings as SA-MARL
(`configs/mappo.toml`); the MPE check runs the authors' simple_spread settings
(`samarl.experiments.mpe_check.PAPER_SETTINGS`).
"""

from __future__ import annotations

from typing import ClassVar, Literal

import torch
from pydantic import Field

from samarl.algos.core.agents import AgentInputs, append_agent_id
from samarl.algos.core.networks import MLP
from samarl.algos.core.onpolicy import GaussianActor, OnPolicyAlgorithm, OnPolicyConfig
from samarl.algos.core.seeding import seeded_init
from samarl.env.spec import EnvSpec

ValueInput = Literal["agent_specific", "state"]

__all__ = ["MAPPO", "MAPPOConfig", "GaussianActor", "ValueInput", "actor_input", "value_input", "value_input_dim"]


class MAPPOConfig(OnPolicyConfig):
    value_input: ValueInput = Field("agent_specific", description="[x, o_i, e_i] (agent_specific) or [x, e_i] (state)")
    critic_hidden: tuple[int, ...] = Field((128, 128), min_length=1, description="MLP widths of the value")
    value_normalization: bool = Field(True, description="values learned on normalised targets (the paper's ValueNorm)")
    value_clip_eps: float | None = Field(0.2, gt=0.0, description="the paper's clipped value loss; None: squared error")


def actor_input(obs: torch.Tensor) -> torch.Tensor:
    """[o_i, e_i]: obs [*, N, O] -> [*, N, O + N]."""
    return append_agent_id(obs)


def value_input(obs: torch.Tensor, state: torch.Tensor, kind: ValueInput) -> AgentInputs:
    """x_i for the centralised value from obs [*, N, O] and state [*, S]: rows [x, o_i, e_i]
    (agent_specific) or [x, e_i] (state), held factored (x once per world; `MLP.forward_agents`)."""
    own = obs if kind == "agent_specific" else obs[..., :0]
    return AgentInputs(state, append_agent_id(own))


def value_input_dim(spec: EnvSpec, kind: ValueInput) -> int:
    return spec.state_dim + (spec.obs_dim if kind == "agent_specific" else 0) + spec.n_agents


class MAPPO(OnPolicyAlgorithm):
    name: ClassVar[str] = "mappo"
    config_class: ClassVar[type[MAPPOConfig]] = MAPPOConfig
    config: MAPPOConfig

    def __init__(
        self, spec: EnvSpec, config: MAPPOConfig, *, device: torch.device | str = "cpu", seed: int = 0
    ) -> None:
        super().__init__(spec, config, device=device, seed=seed)
        c = config
        with seeded_init(self.init_seed):
            self.actor = self.build_actor()
            # V(x_i): [*, N, value_input_dim] -> [*, N, 1] (normalised units with value normalisation)
            self.critic = MLP(
                value_input_dim(spec, c.value_input), 1, c.critic_hidden, c.activation, orthogonal_init=True
            ).to(self.device)
        self.build_optimizers()

    def critic_input(self, obs, state):
        return value_input(obs, state, self.config.value_input)

    def critic_forward(self, x, topology):
        return self.critic.forward_agents(x), {}
