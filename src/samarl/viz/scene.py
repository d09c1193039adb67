"""A plain-data description of one world and one recorded episode, shared by every view."""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass
class SceneData:
    arena_size_m: float
    terrain_depth: np.ndarray  # [G, G] seafloor depth (positive) on a regular grid over the arena
    obstacle_center: np.ndarray  # [K, 3]
    obstacle_radius: np.ndarray  # [K]
    obstacle_is_cylinder: np.ndarray  # [K] bool
    auv_pos: np.ndarray  # [T, N, 3]
    target_pos: np.ndarray  # [T, M, 3]
    assignment: np.ndarray  # [T, N]
    alive: np.ndarray  # [T, N] bool
    ring_points: np.ndarray  # [T, N, 3]
    topology: np.ndarray  # [T, N, N] bool
    role: np.ndarray  # [N] 0 follower, 1 cluster head
    d_target_m: float
    title: str = ""
    dt_s: float = 1.0  # time between recorded steps
    roles: np.ndarray | None = None  # [T, N] role of every step (heads are re-elected); None: `role` throughout

    def role_at(self, t: int) -> np.ndarray:
        """[N] role at step t: the recorded one where the episode has it, else the launch role."""
        return self.role if self.roles is None else self.roles[t]


def scene_from_episode(env, traj: dict[str, np.ndarray], index: int = 0, title: str = "") -> SceneData:
    """Pick world `index` of a batched env and its recorded trajectory (see experiments.evaluate)."""
    ob = env.worlds.obstacles
    active = ob.active[index].cpu().numpy()
    cluster = env.cluster.cpu().numpy()
    role = np.zeros(len(cluster), dtype=np.int64)
    role[np.unique(cluster, return_index=True)[1]] = 1  # the first AUV of each cluster heads it
    return SceneData(
        arena_size_m=env.arena_size,
        terrain_depth=env.worlds.terrain.heights[index].cpu().numpy(),
        obstacle_center=ob.center[index].cpu().numpy()[active],
        obstacle_radius=ob.radius[index].cpu().numpy()[active],
        obstacle_is_cylinder=ob.is_cylinder[index].cpu().numpy()[active],
        auv_pos=traj["auv_pos"][:, index],
        target_pos=traj["target_pos"][:, index],
        assignment=traj["assignment"][:, index],
        alive=traj["alive"][:, index],
        ring_points=traj["ring_points"][:, index],
        topology=traj["topology"][:, index],
        role=role,
        d_target_m=env.cfg.reward.d_target_m,
        title=title,
        dt_s=env.dt,
        roles=traj["roles"][:, index] if "roles" in traj else None,
    )
