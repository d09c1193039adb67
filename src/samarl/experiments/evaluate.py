"""Evaluation of a policy on the metric module: whole episodes, batched, deterministic.

Every episode runs in its own world of one batched environment (seeds disjoint from training
are the caller's choice), the policy maps observations to actions, and the metrics of docs/environment.md: Metrics
come from the environment's `MetricTracker` when each episode ends.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import torch

from samarl.env.tracking_env import TrackingEnv
from samarl.experiments.stats import Summary, interval

Policy = Callable[[torch.Tensor], torch.Tensor]


def run_episodes(env: TrackingEnv, policy: Policy, seed: int, record: bool = False):
    """Run one episode in each of the env's B worlds. Returns (metrics {name: np.ndarray [B]}, trajectory)."""
    if env.autoreset:
        raise ValueError("evaluation needs an environment without auto-reset")
    result = env.reset(seed=seed)
    metrics: dict[str, np.ndarray] = {}
    done = torch.zeros(env.num_envs, dtype=torch.bool, device=env.device)
    traj = _Recorder(env) if record else None
    if traj is not None:
        traj.add(env, result)
    while not done.all():
        with torch.no_grad():
            actions = policy(result.obs)
        result = env.step(actions)
        if traj is not None:
            traj.add(env, result)
        if "episode" in result.info:
            ids = result.info["episode_env_ids"].cpu().numpy()
            for k, v in result.info["episode"].items():
                metrics.setdefault(k, np.full(env.num_envs, np.nan))[ids] = v.cpu().numpy()
            done |= result.done
    return metrics, (traj.arrays() if traj is not None else None)


def summarize(metrics: dict[str, np.ndarray]) -> dict[str, Summary]:
    return {k: interval(v, k) for k, v in metrics.items()}


RECORDED = ("auv_pos", "target_pos", "assignment", "alive", "ring_points", "scene", "topology", "reward", "roles")
"""The arrays of a recorded evaluation (trajectories.npz), each [T + 1, B, ...]."""


class _Recorder:
    """Positions and roles of every step, for views and the replay."""

    def __init__(self, env: TrackingEnv):
        self.frames: dict[str, list[np.ndarray]] = {k: [] for k in RECORDED}

    def add(self, env: TrackingEnv, result) -> None:
        f = self.frames
        f["auv_pos"].append(env.worlds.auv.pos.cpu().numpy())
        f["target_pos"].append(env.worlds.targets.pos.cpu().numpy())
        f["assignment"].append(env.worlds.assignment.cpu().numpy())
        f["alive"].append(env.worlds.alive.cpu().numpy())
        f["ring_points"].append(env.ring_points().cpu().numpy())
        f["scene"].append(result.extras["scene"].cpu().numpy())
        f["topology"].append(result.extras["topology"].cpu().numpy())
        f["reward"].append(result.reward.cpu().numpy())
        f["roles"].append(result.info["roles"].cpu().numpy())

    def arrays(self) -> dict[str, np.ndarray]:
        """Each entry [T+1, B, ...] (time first)."""
        return {k: np.stack(v) for k, v in self.frames.items()}
