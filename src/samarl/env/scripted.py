"""Non-learning reference policies: the scripted controller, the yardstick for the learners, and
uniform random actions, the floor.

Each AUV reads only its own local observation (the same one a learned actor gets) and commands
a velocity:

    v = v_target_est + k_p * (ring slot point - own position)    pursue the ring slot
      + repulsion from teammates closer than `spacing_m`          keep spacing
      + repulsion from the nearest obstacle, the seafloor, walls  avoid obstacles

clipped to the maximum speed. Without a fresh estimate it heads for the estimate it has (the
USV's coarse hint at first), which makes a short search.
"""

from __future__ import annotations

import torch

from samarl.env.observation import CLEARANCE_SCALE_M, DIST_SCALE_M, ObservationLayout


class ScriptedController:
    def __init__(
        self,
        layout: ObservationLayout,
        v_max: float,
        gain_per_s: float = 0.08,
        spacing_m: float = 12.0,
        avoid_m: float = 20.0,
        floor_margin_m: float = 15.0,
    ):
        self.layout, self.v_max = layout, v_max
        self.gain, self.spacing_m, self.avoid_m, self.floor_margin_m = gain_per_s, spacing_m, avoid_m, floor_margin_m

    @classmethod
    def for_env(cls, env, **kwargs) -> "ScriptedController":
        return cls(env.layout, env.v_max, **kwargs)

    def __call__(self, obs: torch.Tensor) -> torch.Tensor:
        """obs [B, N, O] -> actions [B, N, 3] in [-1, 1]."""
        L, v_max = self.layout, self.v_max
        own_vel = L.get(obs, "own_vel") * v_max
        slot = L.get(obs, "ring_slot_rel") * DIST_SCALE_M  # [B, N, 3]
        tgt_vel = L.get(obs, "target_rel_vel") * v_max + own_vel
        cmd = tgt_vel + self.gain * slot

        mates = L.get(obs, "teammates").unflatten(-1, (L.k_neighbors, 8))  # [B, N, K, 8]
        rel = mates[..., :3] * DIST_SCALE_M
        known = mates[..., 7:8]
        d = rel.norm(dim=-1, keepdim=True).clamp(min=1e-3)
        push = ((self.spacing_m - d).clamp(min=0) / self.spacing_m) * (-rel / d) * known
        cmd = cmd + v_max * push.sum(-2)

        obstacle = L.get(obs, "obstacle")
        direction, clearance = obstacle[..., :3], obstacle[..., 3:4] * CLEARANCE_SCALE_M
        cmd = cmd - v_max * ((self.avoid_m - clearance).clamp(min=0) / self.avoid_m) * direction
        altitude = L.get(obs, "own_altitude") * CLEARANCE_SCALE_M
        up = ((self.floor_margin_m - altitude).clamp(min=0) / self.floor_margin_m).squeeze(-1)
        cmd[..., 2] = cmd[..., 2] + v_max * up
        # wall: signed distance to the nearer x / y wall; its sign points towards that wall
        wall = L.get(obs, "wall") * DIST_SCALE_M
        toward_wall = ((self.avoid_m - wall.abs()).clamp(min=0) / self.avoid_m) * torch.sign(wall)
        cmd[..., :2] = cmd[..., :2] - v_max * toward_wall

        speed = cmd.norm(dim=-1, keepdim=True)
        cmd = cmd * (v_max / speed.clamp(min=v_max))
        return (cmd / v_max).clamp(-1.0, 1.0)


def uniform_random_policy(device: torch.device | str, seed: int):
    """Actions drawn uniformly from [-1, 1] for every AUV, obs [B, N, O] -> [B, N, 3], from a
    generator seeded with `seed` on `device`."""
    gen = torch.Generator(device=device).manual_seed(seed)
    return lambda obs: torch.rand(obs.shape[:-1] + (3,), generator=gen, device=obs.device) * 2 - 1
