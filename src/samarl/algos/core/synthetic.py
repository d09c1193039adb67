"""`SyntheticEnv`: a `BatchedMultiAgentEnv` of seeded random tensors, with every field of
`StepResult` filled and every extra its spec names (reward parts, scene labels, a random
topology, reception masks), terminations, truncations and auto-reset. It lets algorithm tests exercise masks and episode ends without a
simulator; it teaches nothing (rewards do not depend on actions).
"""

from __future__ import annotations

from typing import Any

import torch

from samarl.env.spec import EnvSpec, StepResult, reward_extras


class SyntheticEnv:
    def __init__(
        self,
        spec: EnvSpec,
        num_envs: int = 2,
        seed: int = 0,
        terminate_prob: float = 0.05,
        link_prob: float = 0.6,
        device: torch.device | str = "cpu",
    ) -> None:
        self.spec, self.num_envs, self.device = spec, num_envs, torch.device(device)
        self.terminate_prob, self.link_prob = terminate_prob, link_prob
        self.generator = torch.Generator().manual_seed(seed)
        self.t = torch.zeros(num_envs, dtype=torch.long)  # [B] steps into the episode

    def _rand(self, *shape: int) -> torch.Tensor:
        return torch.rand(shape, generator=self.generator)

    def _observe(self) -> dict[str, torch.Tensor]:
        """obs, state and the state extras the spec names (drawn in a fixed order)."""
        b, n, s = self.num_envs, self.spec.n_agents, self.spec
        out = {}
        if "topology" in s.extras:
            out["topology"] = (self._rand(b, n, n) < self.link_prob) | torch.eye(n, dtype=torch.bool)
        if "scene" in s.extras:
            out["scene"] = torch.randint(0, s.n_scenes, (b, n), generator=self.generator)
        out["obs"] = self._rand(b, n, s.obs_dim) * 2 - 1
        out["state"] = self._rand(b, s.state_dim) * 2 - 1
        if "reception" in s.extras:
            out["reception"] = self._rand(b, n) < self.link_prob
        return out

    def _rewards(self) -> dict[str, torch.Tensor]:
        """The reward extras the spec names, each uniform in [-0.5, 0.5]."""
        b, n = self.num_envs, self.spec.n_agents
        return {name: self._rand(b, n) - 0.5 for name in reward_extras(self.spec.extras)}

    def _result(self, obs: dict[str, torch.Tensor], **fields: Any) -> StepResult:
        extras = {k: v for k, v in obs.items() if k not in ("obs", "state")}
        extras.update(fields.pop("extras", {}))
        result = StepResult(obs=obs["obs"], state=obs["state"], extras=extras, **fields)
        for name, value in vars(result).items():
            if isinstance(value, torch.Tensor):
                setattr(result, name, value.to(self.device))
        result.extras = {k: v.to(self.device) for k, v in result.extras.items()}
        return result

    def reset(self, seed: int | None = None) -> StepResult:
        if seed is not None:
            self.generator.manual_seed(seed)
        b, n = self.num_envs, self.spec.n_agents
        self.t.zero_()
        zeros, no = torch.zeros(b, n), torch.zeros(b, dtype=torch.bool)
        rewards = {name: zeros for name in reward_extras(self.spec.extras)}
        return self._result(self._observe(), reward=zeros, terminated=no, truncated=no, extras=rewards)

    def step(self, actions: torch.Tensor) -> StepResult:
        b, n = self.num_envs, self.spec.n_agents
        if tuple(actions.shape) != (b, n, self.spec.act_dim):
            raise ValueError(f"actions must be {(b, n, self.spec.act_dim)}, got {tuple(actions.shape)}")
        self.t += 1
        final = self._observe()
        rewards = self._rewards()
        reward = sum(rewards.values()) if rewards else self._rand(b, n) - 0.5
        terminated = self._rand(b) < self.terminate_prob
        truncated = ~terminated & (self.t >= self.spec.episode_limit)
        done = terminated | truncated
        fresh = self._observe()
        self.t[done] = 0
        after = {
            name: torch.where(done.view(-1, *(1,) * (value.dim() - 1)), fresh[name], value)
            for name, value in final.items()
        }
        return self._result(
            after,
            reward=reward,
            terminated=terminated,
            truncated=truncated,
            final_obs=final["obs"],
            final_state=final["state"],
            extras=rewards,
        )

    def state_dict(self) -> dict[str, Any]:
        return {"generator": self.generator.get_state(), "t": self.t.clone()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.generator.set_state(state["generator"])
        self.t.copy_(state["t"])
