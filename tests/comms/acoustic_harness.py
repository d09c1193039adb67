"""A small harness to drive `AcousticNetwork` directly with hand-placed nodes (no environment)."""

from __future__ import annotations

import dataclasses

import torch

from samarl.comms.acoustic import AcousticNetwork
from samarl.comms.network import NetworkInput
from samarl.env.config import load_config
from samarl.world.obstacles import Obstacles

# A channel without fading, bursts or multipath ceiling: nothing is lost inside a few km but to
# collisions, shadowing and half-duplex, so those can be tested on their own.
LOSSLESS = {
    "network.channel.fading": "none",
    "network.channel.burst_fraction": 0.0,
    "network.channel.multipath_ceiling_db": None,
}


def make_network(preset: str = "4v2-calm", num_envs: int = 1, seed: int = 0, **overrides) -> AcousticNetwork:
    cfg = load_config(preset, overrides)
    return AcousticNetwork(
        cfg.network,
        num_envs,
        cfg.episode.n_auvs,
        cfg.episode.n_targets,
        "cpu",
        arena_size_m=cfg.world.arena.size_m,
        depth_m=cfg.world.arena.depth_max_m,
        dt_s=cfg.episode.dt_s,
        generator=torch.Generator().manual_seed(seed),
    )


def network_input(net: AcousticNetwork, pos: torch.Tensor, time_s: float, **fields) -> NetworkInput:
    """Input at mission time `time_s` with every AUV at `pos [B, N, 3]` (own estimate = truth) and
    nothing detected; `fields` override any NetworkInput field."""
    B, N, _ = pos.shape
    M = net.n_targets
    assign = torch.arange(N) * M // N  # balanced blocks
    base = dict(
        time_s=torch.full((B,), float(time_s)),
        pos_est=pos,
        vel_est=torch.zeros(B, N, 3),
        true_pos=pos,
        alive=torch.ones(B, N, dtype=torch.bool),
        det_target=assign.expand(B, N).clone(),
        det_info=torch.eye(3).expand(B, N, 3, 3).clone(),
        det_info_vec=torch.zeros(B, N, 3),
        det_valid=torch.zeros(B, N, dtype=torch.bool),
        det_rel_pos=torch.zeros(B, N, 3),
        head_assignment=assign.expand(B, N).clone(),
        head_ring_slot=torch.zeros(B, N, dtype=torch.long),
        head_ring_group=torch.ones(B, N, dtype=torch.long),
        head_ring_phase=torch.zeros(B, M),
        head_est_pos=torch.zeros(B, M, 3),
        head_est_vel=torch.zeros(B, M, 3),
        head_est_std=torch.ones(B, M),
        head_est_age_s=torch.zeros(B, M),
        instant_reward=torch.zeros(B, N),
        error_flags=torch.zeros(B, N, dtype=torch.int32),
        obstacles=None,
    )
    base.update(fields)
    return NetworkInput(**base)


def line_positions(num_envs: int, distances_m: list[float], depth_m: float = 40.0) -> torch.Tensor:
    """AUV 0 at the origin and AUV i at x = distances_m[i - 1], all at one depth: [B, N, 3]."""
    xs = torch.tensor([0.0, *distances_m])
    pos = torch.stack([xs, torch.zeros_like(xs), torch.full_like(xs, -depth_m)], -1)
    return pos.expand(num_envs, -1, -1).clone()


def sphere(num_envs: int, center: tuple[float, float, float], radius_m: float) -> Obstacles:
    return Obstacles(
        center=torch.tensor(center).expand(num_envs, 1, 3).clone(),
        radius=torch.full((num_envs, 1), radius_m),
        is_cylinder=torch.zeros(num_envs, 1, dtype=torch.bool),
        active=torch.ones(num_envs, 1, dtype=torch.bool),
    )


def snapshot(out):
    """A copy of a NetworkOutput (the network's tables are only valid until its next exchange)."""
    return dataclasses.replace(out, **{f.name: getattr(out, f.name).clone() for f in dataclasses.fields(out)})


def run(net: AcousticNetwork, pos: torch.Tensor, steps: int, start_s: float = 0.0, **fields):
    """Reset at `start_s`, then step the clock `steps` times by dt; returns the outputs of every step."""
    B = pos.shape[0]
    net.reset(torch.arange(B), network_input(net, pos, start_s, **fields))
    outs = [snapshot(net.exchange(network_input(net, pos, start_s, **fields)))]
    for k in range(1, steps + 1):
        outs.append(snapshot(net.exchange(network_input(net, pos, start_s + k * net.dt, **fields))))
    return outs
