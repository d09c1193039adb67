"""PettingZoo `ParallelEnv` adapter over one world of the batched environment.

Agents are named ``auv_0 .. auv_{N-1}``. Observations are float32 numpy vectors in
Box(-10, 10), actions Box(-1, 1, (3,)) (a commanded velocity over ground / v_max). `state()`
returns the global state for centralised critics. All agents finish together.
"""

from __future__ import annotations


import numpy as np
import torch
from gymnasium import spaces
from pettingzoo import ParallelEnv

from samarl.env.config import ScenarioConfig
from samarl.env.observation import CLIP


class TrackingParallelEnv(ParallelEnv):
    metadata = {"name": "samarl_tracking_v0", "render_modes": [], "is_parallelizable": True}

    def __init__(self, cfg: ScenarioConfig, device: str | torch.device = "cpu", render_mode: str | None = None):
        from samarl.env.tracking_env import TrackingEnv

        if render_mode is not None:
            raise ValueError(f"render_mode={render_mode!r} is not supported; use samarl.viz for views")
        self.render_mode = render_mode
        self._env = TrackingEnv(cfg, num_envs=1, device=device, seed=0)
        n = self._env.n_agents
        self.possible_agents = [f"auv_{i}" for i in range(n)]
        self.agents: list[str] = []
        self._obs_space = spaces.Box(-CLIP, CLIP, (self._env.spec.obs_dim,), np.float32)
        self._act_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
        self.state_space = spaces.Box(-np.inf, np.inf, (self._env.spec.state_dim,), np.float32)
        self._state = np.zeros(self._env.spec.state_dim, np.float32)

    def observation_space(self, agent: str) -> spaces.Box:
        return self._obs_space  # the same object every call, as PettingZoo asks

    def action_space(self, agent: str) -> spaces.Box:
        return self._act_space

    @property
    def batched(self):
        """The underlying batched environment (B = 1)."""
        return self._env

    def _split(self, tensor: torch.Tensor) -> dict[str, np.ndarray]:
        arr = tensor[0].cpu().numpy().astype(np.float32)
        return {a: arr[i] for i, a in enumerate(self.possible_agents)}

    def reset(self, seed: int | None = None, options: dict | None = None):
        result = self._env.reset(seed=seed)
        self.agents = list(self.possible_agents)
        self._state = result.state[0].cpu().numpy().astype(np.float32)
        scene = result.extras["scene"][0].cpu().numpy()
        infos = {a: {"scene": int(scene[i])} for i, a in enumerate(self.agents)}
        return self._split(result.obs), infos

    def step(self, actions: dict[str, np.ndarray]):
        if not self.agents:
            raise RuntimeError("step() called after the episode ended; call reset()")
        unknown = set(actions) - set(self.agents)
        if unknown:
            raise ValueError(f"actions for unknown agents {sorted(unknown)}; agents are {self.agents}")
        act = np.zeros((1, len(self.possible_agents), 3), np.float32)
        for i, a in enumerate(self.possible_agents):
            if a in actions:  # an agent without an action holds still (zero setpoints)
                given = np.asarray(actions[a], np.float32)
                if given.size != 3:
                    raise ValueError(
                        f"the action of {a} must hold 3 values (the action space {self.action_space(a)}), "
                        f"got shape {given.shape}"
                    )
                act[0, i] = given.reshape(3)
        result = self._env.step(torch.from_numpy(act))
        obs = self._split(result.obs)
        rew = result.reward[0].cpu().numpy()
        rewards = {a: float(rew[i]) for i, a in enumerate(self.possible_agents)}
        term = bool(result.terminated[0])
        trunc = bool(result.truncated[0])
        scene = result.extras["scene"][0].cpu().numpy()
        flags = result.info["error_flags"][0].cpu().numpy()
        infos = {a: {"scene": int(scene[i]), "error_flags": int(flags[i])} for i, a in enumerate(self.possible_agents)}
        terminations = {a: term for a in self.possible_agents}
        truncations = {a: trunc for a in self.possible_agents}
        self._state = result.state[0].cpu().numpy().astype(np.float32)
        if term or trunc:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        return self._state

    def close(self) -> None:
        return None
