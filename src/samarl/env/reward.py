"""The multi-objective reward of docs/environment.md: Reward, every component on its own, and SA-MARL's split.

Each function takes batched tensors ([B, N, ...]) and returns [B, N]; the weights are applied in
`compute_reward`, which also forms the scene / general split:

    scene   = w_track * r_track + w_vel * r_vel + w_approach * r_approach
    general = w_form * r_form + w_smooth * r_smooth + w_safety * r_safety
    total   = scene + general
"""

from __future__ import annotations

import dataclasses
import math

import torch

from samarl.env.config import RewardConfig
from samarl.world.tensorops import as_float, batch_last, gt, lt

COMPONENTS = ("track", "form", "smooth", "vel", "safety", "approach")


def tracking_reward(dist_m: torch.Tensor, d_target: float) -> torch.Tensor:
    """r_track = d_target / (d_target + |d_ij - d_target|): 1 on the ring, 1/2 one ring radius off."""
    return d_target / (d_target + (dist_m - d_target).abs())


def approach_potential(off_m: torch.Tensor, scale_m: float) -> torch.Tensor:
    """Phi = -off / scale: 0 on the goal, -1 per `scale_m` metres off it. `off_m` is |d_ij - d_target|
    (the ring around the target) or the distance to the AUV's ring slot point (`approach_to`)."""
    return -off_m / scale_m


def approach_shaping(off_before_m: torch.Tensor, off_m: torch.Tensor, cfg: RewardConfig) -> torch.Tensor:
    """r_approach = gamma_a Phi(s') - Phi(s) (Ng, Harada & Russell 1999): potential-based, so the
    optimal policy of a learner discounting with gamma_a is the one without it. `off_before_m` is
    the distance at the start of the step with the assignment then in force, `off_m` at its end."""
    scale = cfg.approach_scale_m
    return cfg.approach_gamma * approach_potential(off_m, scale) - approach_potential(off_before_m, scale)


def formation_reward(
    pair_dist: torch.Tensor,
    same_target: torch.Tensor,
    teammates: torch.Tensor,
    group_size: torch.Tensor,
    cfg: RewardConfig,
) -> torch.Tensor:
    """r_form = -mean_k |d_ik - d_form| / d_form over teammates on the same target,
    with d_form = 2 d_target sin(pi / n_j) the side of the regular n_j-gon on the ring (0 for
    n_j = 1), minus `spacing_penalty` for every live teammate closer than d_auv.

    pair_dist [B, N, N]; same_target / teammates [B, N, N] bool or 0/1 (i != k, both alive);
    group_size [B, N] (n_j of i's target). Computed batch-last ([k, i, B], see
    `samarl.world.tensorops.batch_last`), so the sums over k run over the outer dim.
    """
    dtype = pair_dist.dtype
    pair = batch_last(pair_dist)  # [N (k), N (i), B]
    same = batch_last(as_float(same_target, dtype))
    n = batch_last(group_size.to(dtype))  # [N, B]
    d_form = 2.0 * cfg.d_target_m * torch.sin(math.pi / n.clamp(min=1.0))  # 0 when n_j = 1
    err = (pair - d_form).abs_().div_(d_form.clamp(min=1e-6))  # [N, N, B]
    mean_err = (err * same).sum(0).div_(same.sum(0).clamp_(min=1.0)).mul_(gt(n, 1.0))
    too_close = (lt(pair, cfg.d_auv_m) * batch_last(as_float(teammates, dtype))).sum(0)
    return (-mean_err).sub_(too_close, alpha=cfg.spacing_penalty).t().contiguous()


def smoothness_reward(vel: torch.Tensor, prev_vel: torch.Tensor, a_max: float, dt: float) -> torch.Tensor:
    """r_smooth = -||v_i(t) - v_i(t-1)|| / (a_max dt): -1 at the acceleration limit."""
    return -(vel - prev_vel).norm(dim=-1) / (a_max * dt)


def velocity_reward(vel: torch.Tensor, target_vel: torch.Tensor, v_max: float) -> torch.Tensor:
    """r_vel = -||v_i - v_j|| / v_max, v_j the assigned target's velocity."""
    return -(vel - target_vel).norm(dim=-1) / v_max


def safety_reward(collided: torch.Tensor) -> torch.Tensor:
    """-1 for a step in which the AUV hit another AUV, an obstacle, the seafloor or a wall."""
    return -as_float(collided)


@dataclasses.dataclass
class Reward:
    total: torch.Tensor  # [B, N]
    scene: torch.Tensor  # [B, N]
    general: torch.Tensor  # [B, N]
    components: dict[str, torch.Tensor]  # unweighted r_track, r_form, ... each [B, N]


def compute_reward(
    *,
    dist_m: torch.Tensor,
    approach_before_m: torch.Tensor,
    approach_m: torch.Tensor,
    pair_dist: torch.Tensor,
    same_target: torch.Tensor,
    teammates: torch.Tensor,
    group_size: torch.Tensor,
    vel: torch.Tensor,
    prev_vel: torch.Tensor,
    target_vel: torch.Tensor,
    collided: torch.Tensor,
    alive: torch.Tensor,
    cfg: RewardConfig,
    v_max: float,
    a_max: float,
    dt: float,
) -> Reward:
    comp = {
        "track": tracking_reward(dist_m, cfg.d_target_m),
        "form": formation_reward(pair_dist, same_target, teammates, group_size, cfg),
        "smooth": smoothness_reward(vel, prev_vel, a_max, dt),
        "vel": velocity_reward(vel, target_vel, v_max),
        "safety": safety_reward(collided),
        "approach": approach_shaping(approach_before_m, approach_m, cfg),
    }
    live = as_float(alive)
    comp = {k: v * live for k, v in comp.items()}
    if cfg.coordination_range_m is not None:
        # Velocity consistency and formation are the encirclement's terms: an AUV still closing in is
        # not paid to match the target's velocity or its teammates' spacing.
        near = as_float(dist_m <= cfg.coordination_range_m)
        comp["vel"], comp["form"] = comp["vel"] * near, comp["form"] * near
    scene = cfg.w_track * comp["track"] + cfg.w_vel * comp["vel"] + cfg.w_approach * comp["approach"]
    general = cfg.w_form * comp["form"] + cfg.w_smooth * comp["smooth"] + cfg.w_safety * comp["safety"]
    return Reward(total=scene + general, scene=scene, general=general, components=comp)
