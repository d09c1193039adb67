"""Scene labels of docs/environment.md: Scenes, one per AUV and step, by rule (highest priority first).

    3 obstacle avoidance: an obstacle, the seafloor or a wall within `scene_obstacle_range_m`
    2 encirclement:       a fresh target estimate and d_ij <= 2 d_target
    1 tracking:           a fresh target estimate, farther away
    0 search:             no estimate younger than `fresh_age_s`

d_ij is the true distance to the assigned target (the labels supervise SA-MARL's scene head and
score it; they are not part of any observation).
"""

from __future__ import annotations

import enum

import torch


class Scene(enum.IntEnum):
    SEARCH = 0
    TRACKING = 1
    ENCIRCLEMENT = 2
    OBSTACLE_AVOIDANCE = 3


N_SCENES = len(Scene)


def label_scenes(
    clearance_m: torch.Tensor,
    estimate_age_s: torch.Tensor,
    dist_m: torch.Tensor,
    *,
    obstacle_range_m: float,
    fresh_age_s: float,
    d_target_m: float,
) -> torch.Tensor:
    """clearance_m [B, N]: distance to the nearest obstacle, seafloor or wall. Returns long [B, N]."""
    fresh = estimate_age_s < fresh_age_s
    scene = torch.full_like(dist_m, int(Scene.SEARCH), dtype=torch.long)
    scene = torch.where(fresh, torch.full_like(scene, int(Scene.TRACKING)), scene)
    scene = torch.where(fresh & (dist_m <= 2.0 * d_target_m), torch.full_like(scene, int(Scene.ENCIRCLEMENT)), scene)
    scene = torch.where(clearance_m <= obstacle_range_m, torch.full_like(scene, int(Scene.OBSTACLE_AVOIDANCE)), scene)
    return scene
