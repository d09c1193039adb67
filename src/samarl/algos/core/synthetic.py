"""`SyntheticEnv`: a `BatchedMultiAgentEnv` of seeded random tensors, with every field of
`StepResult` filled (scene labels, a random topology, reception masks, terminations,
truncations, auto-reset). It lets algorithm tests exercise masks and episode ends without a
simulator; it teaches nothing (rewards do not depend on actions).
"""

from __future__ import annotations

from typing import Any

import torch

from samarl.env.spec import EnvSpec, StepResult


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
        b, n, s = self.num_envs, self.spec.n_agents, self.spec
        topology = (self._rand(b, n, n) < self.link_prob) | torch.eye(n, dtype=torch.bool)
        scene = (
            torch.randint(0, s.n_scenes, (b, n), generator=self.generator)
            if s.n_scenes
            else torch.full((b, n), -1, dtype=torch.long)
        )
        return {
            "obs": self._rand(b, n, s.obs_dim) * 2 - 1,
            "state": self._rand(b, s.state_dim) * 2 - 1,
            "scene": scene,
            "topology": topology,
            "reception": self._rand(b, n) < self.link_prob,
        }

    def _to_device(self, result: StepResult) -> StepResult:
        for name, value in vars(result).items():
            if isinstance(value, torch.Tensor):
                setattr(result, name, value.to(self.device))
        return result

    def reset(self, seed: int | None = None) -> StepResult:
        if seed is not None:
            self.generator.manual_seed(seed)
        b, n = self.num_envs, self.spec.n_agents
        self.t.zero_()
        zeros, no = torch.zeros(b, n), torch.zeros(b, dtype=torch.bool)
        return self._to_device(
            StepResult(
                reward=zeros, reward_scene=zeros, reward_general=zeros, terminated=no, truncated=no, **self._observe()
            )
        )

    def step(self, actions: torch.Tensor) -> StepResult:
        b, n = self.num_envs, self.spec.n_agents
        if tuple(actions.shape) != (b, n, self.spec.act_dim):
            raise ValueError(f"actions must be {(b, n, self.spec.act_dim)}, got {tuple(actions.shape)}")
        self.t += 1
        final = self._observe()
        reward_scene, reward_general = self._rand(b, n) - 0.5, self._rand(b, n) - 0.5
        terminated = self._rand(b) < self.terminate_prob
        truncated = ~terminated & (self.t >= self.spec.episode_limit)
        done = terminated | truncated
        fresh = self._observe()
        self.t[done] = 0
        return self._to_device(
            StepResult(
                obs=torch.where(done[:, None, None], fresh["obs"], final["obs"]),
                state=torch.where(done[:, None], fresh["state"], final["state"]),
                reward=reward_scene + reward_general,
                reward_scene=reward_scene,
                reward_general=reward_general,
                scene=torch.where(done[:, None], fresh["scene"], final["scene"]),
                terminated=terminated,
                truncated=truncated,
                topology=torch.where(done[:, None, None], fresh["topology"], final["topology"]),
                reception=torch.where(done[:, None], fresh["reception"], final["reception"]),
                final_obs=final["obs"],
                final_state=final["state"],
            )
        )

    def state_dict(self) -> dict[str, Any]:
        return {"generator": self.generator.get_state(), "t": self.t.clone()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.generator.set_state(state["generator"])
        self.t.copy_(state["t"])
