"""MPE2's `simple_spread_v3` as a `BatchedMultiAgentEnv`: the validation task whose published
results the baselines are compared with (docs/baselines.md).

B copies of `mpe2.simple_spread_v3.parallel_env(N, max_cycles, continuous_actions=True,
local_ratio)` are stepped one after the other in Python: PettingZoo's API steps one environment
at a time, so a batched step costs B single steps (about 0.4 ms each for N = 3 on one core).

Conventions (docs/algorithms-core.md):
- **Actions**: mpe2's continuous action of a moving, silent agent is 5 numbers in [0, 1],
  (no_action, left, right, down, up), and the force is u = (right - left, up - down) times the
  agent's sensitivity. Our action a in [-1, 1]^2 is that u directly: a_x > 0 becomes `right`,
  a_x < 0 becomes `left` (likewise y), `no_action` is unused. act_dim = 2, and the map reaches
  exactly the forces the 5-number action can produce.
- **State**: the concatenation of the N observations in agent order, which is what mpe2's
  `state()` returns (tested), built from the observations instead of recomputing them.
- **Reward split**: mpe2 gives agent i  r_i = (1 - rho) r_global + rho r_local,i  with
  rho = local_ratio, r_global = -sum_landmarks min_agents distance (coverage) and
  r_local,i = -(number of agents colliding with i). The extras `reward_scene` = (1 - rho) r_global
  (the shared task term) and `reward_general` = rho r_local,i (the safety term), computed from the
  world with mpe2's formulas, vectorised; their sum equals mpe2's reward (tested).
- **Extras**: those two only. The task has no scenes (n_scenes = 0) and no network: no `scene`,
  `topology` or `reception`, so an algorithm that reads the topology attends over every agent.
- `terminated` always False, `truncated` after `max_cycles` steps; ended episodes reset
  automatically (`final_obs` / `final_state` hold their last observation and state).
- **Seeds**: copy k is first reset with a seed drawn from numpy's SeedSequence([seed, k]), then
  continues its own generator across episodes; `reset(seed)` reseeds every copy that way.
- **mpe2 versions**: mpe2 1.2 renamed the task `simple_spread_v4` and dropped the `_v3` module.
  Its new options (curriculum, success termination, partial observability) are off by default,
  and with them off it steps the same episodes as `simple_spread_v3` of mpe2 1.1. The check is
  `tests/algos/test_mpe_adapter.py`: it replays an mpe2 1.1.1 episode on the installed module. So
  the task keeps its name, `simple_spread_v3`, with either version (`simple_spread_module`), and
  the name `simple_spread_v4` is accepted as the same task.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from samarl.env.seeding import independent_seeds
from samarl.env.spec import EnvSpec, StepResult, usable_device

SCENARIOS = ("simple_spread_v3", "simple_spread_v4")  # one task (module docstring, "mpe2 versions")


def simple_spread_module() -> Any:
    """mpe2's simple_spread module: `simple_spread_v3` where the installed mpe2 has it (1.1), else
    `simple_spread_v4` (1.2 and later), whose default options step the same episodes."""
    try:
        from mpe2 import simple_spread_v3 as module
    except ImportError:
        from mpe2 import simple_spread_v4 as module
    return module


def to_mpe_action(actions: np.ndarray) -> np.ndarray:
    """a [..., 2] in [-1, 1] -> mpe2's continuous action [..., 5] = (0, left, right, down, up)."""
    x, y = actions[..., 0], actions[..., 1]
    zero = np.zeros_like(x)
    return np.stack([zero, np.maximum(-x, 0.0), np.maximum(x, 0.0), np.maximum(-y, 0.0), np.maximum(y, 0.0)], axis=-1)


class MPEBatchedEnv:
    """B copies of an MPE2 parallel environment behind the batched interface."""

    def __init__(
        self,
        name: str = "simple_spread_v3",
        num_envs: int = 1,
        seed: int = 0,
        device: torch.device | str = "cpu",
        n_agents: int = 3,
        max_cycles: int = 25,
        local_ratio: float = 0.5,
    ) -> None:
        if name not in SCENARIOS:
            raise ValueError(f"unknown MPE scenario {name!r}; supported: {', '.join(SCENARIOS)}")
        simple_spread = simple_spread_module()

        self.num_envs, self.device, self.seed = num_envs, usable_device(device), seed
        self.local_ratio, self.max_cycles = local_ratio, max_cycles
        self.envs = [
            simple_spread.parallel_env(
                N=n_agents, max_cycles=max_cycles, continuous_actions=True, local_ratio=local_ratio
            )
            for _ in range(num_envs)
        ]
        first = self.envs[0]
        self.agent_names = list(first.possible_agents)
        obs_dim = first.observation_space(self.agent_names[0]).shape[0]
        self.spec = EnvSpec(
            n_agents=n_agents,
            obs_dim=obs_dim,
            state_dim=n_agents * obs_dim,
            act_dim=2,
            n_scenes=0,
            episode_limit=max_cycles,
            extras=("reward_scene", "reward_general"),
        )
        self._needs_seed = True
        self._obs = np.zeros((num_envs, n_agents, obs_dim), dtype=np.float32)  # [B, N, O]

    # ---------------------------------------------------------------- reward split

    def _reward_split(self) -> tuple[np.ndarray, np.ndarray]:
        """(reward_scene, reward_general), each [B, N], from the worlds' positions (mpe2's
        Scenario.global_reward and Scenario.reward, vectorised over copies and agents)."""
        worlds = [env.unwrapped.world for env in self.envs]
        agent_pos = np.array([[a.state.p_pos for a in w.agents] for w in worlds])  # [B, N, 2]
        landmark_pos = np.array([[lm.state.p_pos for lm in w.landmarks] for w in worlds])  # [B, L, 2]
        size = np.array([[a.size for a in w.agents] for w in worlds])  # [B, N]
        dist_to_landmark = np.linalg.norm(agent_pos[:, :, None] - landmark_pos[:, None], axis=-1)  # [B, N, L]
        r_global = -dist_to_landmark.min(axis=1).sum(axis=-1)  # [B]
        pair_dist = np.linalg.norm(agent_pos[:, :, None] - agent_pos[:, None], axis=-1)  # [B, N, N]
        touching = pair_dist < size[:, :, None] + size[:, None, :]
        np.einsum("bii->bi", touching)[...] = False  # an agent does not collide with itself
        r_local = -touching.sum(axis=-1).astype(np.float64)  # [B, N]
        n = self.spec.n_agents
        scene = np.repeat(((1.0 - self.local_ratio) * r_global)[:, None], n, axis=1)
        return scene, self.local_ratio * r_local

    # ---------------------------------------------------------------- interface

    def _tensor(self, x: np.ndarray, dtype: torch.dtype = torch.float32) -> torch.Tensor:
        return torch.as_tensor(np.asarray(x), dtype=dtype, device=self.device)

    def _stack_obs(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        return np.stack([obs[a] for a in self.agent_names])  # [N, O]

    def _result(
        self,
        obs: np.ndarray,
        reward_scene: np.ndarray,
        reward_general: np.ndarray,
        truncated: np.ndarray,
        final_obs: np.ndarray | None,
    ) -> StepResult:
        b = self.num_envs
        as_state = lambda o: self._tensor(o.reshape(b, -1))  # noqa: E731 - state = concatenated obs
        scene_r, general_r = self._tensor(reward_scene), self._tensor(reward_general)
        return StepResult(
            obs=self._tensor(obs),
            state=as_state(obs),
            reward=scene_r + general_r,
            terminated=torch.zeros(b, dtype=torch.bool, device=self.device),
            truncated=self._tensor(truncated, torch.bool),
            final_obs=None if final_obs is None else self._tensor(final_obs),
            final_state=None if final_obs is None else as_state(final_obs),
            extras={"reward_scene": scene_r, "reward_general": general_r},
        )

    def reset(self, seed: int | None = None) -> StepResult:
        """Reset every copy; with a seed (or on the first reset) reseed copy k from (seed, k)."""
        if seed is not None:
            self.seed, self._needs_seed = seed, True
        seeds = independent_seeds(self.seed, self.num_envs) if self._needs_seed else [None] * self.num_envs
        self._needs_seed = False
        for k, (env, s) in enumerate(zip(self.envs, seeds)):
            obs, _ = env.reset(seed=s)
            self._obs[k] = self._stack_obs(obs)
        b, n = self.num_envs, self.spec.n_agents
        zeros = np.zeros((b, n))
        return self._result(self._obs.copy(), zeros, zeros, np.zeros(b, dtype=bool), None)

    def step(self, actions: torch.Tensor) -> StepResult:
        """actions [B, N, 2] in [-1, 1] -> the next step (ended copies already reset)."""
        mpe_actions = to_mpe_action(actions.detach().cpu().numpy().astype(np.float32).clip(-1.0, 1.0))  # [B, N, 5]
        truncated = np.zeros(self.num_envs, dtype=bool)
        for k, env in enumerate(self.envs):
            obs, _, terms, truncs, _ = env.step(dict(zip(self.agent_names, mpe_actions[k])))
            self._obs[k] = self._stack_obs(obs)
            truncated[k] = any(truncs.values()) or any(terms.values())
        reward_scene, reward_general = self._reward_split()  # before any copy resets
        final_obs = None
        if truncated.any():
            final_obs = self._obs.copy()
            for k in np.flatnonzero(truncated):
                obs, _ = self.envs[k].reset()
                self._obs[k] = self._stack_obs(obs)
        return self._result(self._obs.copy(), reward_scene, reward_general, truncated, final_obs)

    # ---------------------------------------------------------------- checkpointing

    def state_dict(self) -> dict[str, Any]:
        """Every copy's world (positions, velocities), step count and generator, so a resumed run
        continues mid-episode exactly."""
        copies = []
        for env in self.envs:
            raw = env.unwrapped
            copies.append(
                {
                    "agents": [
                        (a.state.p_pos.copy(), a.state.p_vel.copy(), a.state.c.copy()) for a in raw.world.agents
                    ],
                    "landmarks": [(lm.state.p_pos.copy(), lm.state.p_vel.copy()) for lm in raw.world.landmarks],
                    "steps": raw.steps,
                    "np_random": raw.np_random.bit_generator.state,
                }
            )
        return {"copies": copies, "seed": self.seed, "needs_seed": self._needs_seed, "obs": self._obs.copy()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for env, saved in zip(self.envs, state["copies"], strict=True):
            env.reset()  # restores PettingZoo's bookkeeping (live agents, flags); the world is overwritten below
            raw = env.unwrapped
            for a, (pos, vel, c) in zip(raw.world.agents, saved["agents"]):
                a.state.p_pos, a.state.p_vel, a.state.c = pos.copy(), vel.copy(), c.copy()
            for lm, (pos, vel) in zip(raw.world.landmarks, saved["landmarks"]):
                lm.state.p_pos, lm.state.p_vel = pos.copy(), vel.copy()
            raw.steps = saved["steps"]
            raw.np_random.bit_generator.state = saved["np_random"]
        self.seed, self._needs_seed = state["seed"], state["needs_seed"]
        self._obs[...] = state["obs"]


def make_mpe_env(
    name: str = "simple_spread_v3",
    num_envs: int = 1,
    seed: int = 0,
    device: torch.device | str = "cpu",
    **kwargs: Any,
) -> MPEBatchedEnv:
    """`make_mpe_env("simple_spread_v3", num_envs=B, seed=s)`; kwargs: n_agents (3), max_cycles (25),
    local_ratio (0.5)."""
    return MPEBatchedEnv(name, num_envs=num_envs, seed=seed, device=device, **kwargs)
