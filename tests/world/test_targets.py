import math

import pytest
import torch

from samarl.world.config import TargetConfig, WorldConfig
from samarl.world.obstacles import Obstacles
from samarl.world.targets import EVASIVE, RANDOM_TURN, WAYPOINT, TargetState, step_targets
from samarl.world.terrain import Terrain

ARENA = 600.0
B, M, N = 32, 4, 4


def _flat_terrain(b: int = 1) -> Terrain:
    return Terrain(heights=torch.full((b, 3, 3), 140.0), size_m=ARENA)


def _no_obstacles(b: int = 1) -> Obstacles:
    return Obstacles(
        center=torch.zeros(b, 0, 3),
        radius=torch.zeros(b, 0),
        is_cylinder=torch.zeros(b, 0, dtype=torch.bool),
        active=torch.zeros(b, 0, dtype=torch.bool),
    )


@pytest.fixture(scope="module")
def rollout():
    """20 minutes of mixed targets among obstacles, chased by AUVs at 2.2 m/s."""
    cfg = WorldConfig(targets=TargetConfig(motion="mixed"))
    gen = torch.Generator().manual_seed(0)
    terrain = Terrain.sample(cfg.arena, B, gen, "cpu")
    start = torch.cat([(torch.rand(B, M, 2, generator=gen) * 2 - 1) * 200, torch.full((B, M, 1), -50.0)], -1)
    obstacles = Obstacles.sample(cfg.obstacles, terrain, ARENA, B, gen, "cpu", keep_out=start)
    state = TargetState.sample(cfg.targets, start, B, gen, "cpu", terrain, obstacles=obstacles)
    auv = torch.zeros(B, N, 3)
    auv[..., 2] = -40.0
    positions, velocities, headings, evading = [state.pos], [state.vel], [state.heading], []
    for _ in range(1200):
        gap = state.pos - auv
        auv = auv + gap / gap.norm(dim=-1, keepdim=True).clamp_min(1e-6) * gap.norm(dim=-1, keepdim=True).clamp(max=2.2)
        state = step_targets(state, auv, obstacles, terrain, ARENA, 1.0, cfg.targets, gen)
        positions.append(state.pos)
        velocities.append(state.vel)
        headings.append(state.heading)
        evading.append(state.evading)
    return dict(
        cfg=cfg,
        state=state,
        terrain=terrain,
        obstacles=obstacles,
        pos=torch.stack(positions),
        vel=torch.stack(velocities),
        heading=torch.stack(headings),
        evading=torch.stack(evading),
    )


def test_targets_stay_inside_the_arena_and_below_the_surface(rollout):
    pos = rollout["pos"]
    assert pos[..., :2].abs().max() < ARENA / 2
    assert pos[..., 2].max() < 0.0


def test_targets_stay_above_the_seafloor_and_out_of_obstacles(rollout):
    pos, terrain, obstacles = rollout["pos"], rollout["terrain"], rollout["obstacles"]
    t, b, m, _ = pos.shape
    flat = pos.permute(1, 0, 2, 3).reshape(b, t * m, 3)
    assert (flat[..., 2] - terrain.floor_z(flat)).min() > 10.0
    assert obstacles.signed_distance(flat).min() > rollout["cfg"].targets.collision_radius_m


def test_targets_are_slower_than_the_auvs_even_when_evading(rollout):
    speed = rollout["vel"].norm(dim=-1)
    assert rollout["evading"].any()
    assert speed.max() <= rollout["cfg"].targets.evasive_speed_max_m_s + 1e-5
    assert speed.max() < rollout["cfg"].auv.max_speed_m_s


def test_heading_turns_no_faster_than_the_turn_rate(rollout):
    turn = torch.remainder(rollout["heading"].diff(dim=0) + math.pi, 2 * math.pi) - math.pi
    assert turn.abs().max() <= math.radians(rollout["cfg"].targets.max_turn_rate_deg_s) + 1e-5


def test_mixed_targets_use_every_motion_model(rollout):
    motion = rollout["state"].motion
    assert {RANDOM_TURN, EVASIVE, WAYPOINT} <= set(motion.flatten().tolist())


def _single(motion: str, start, heading: float, **kw) -> tuple[TargetState, TargetConfig]:
    cfg = TargetConfig(motion=motion, **kw)
    gen = torch.Generator().manual_seed(0)
    state = TargetState.sample(cfg, torch.tensor([[start]]), 1, gen, "cpu", _flat_terrain())
    state.heading[:] = heading
    state.heading_goal[:] = heading
    return state, cfg


def test_evasive_target_speeds_up_when_an_auv_comes_within_trigger_range():
    state, cfg = _single("evasive", [0.0, 0.0, -50.0], 0.0)
    gen = torch.Generator().manual_seed(1)
    base = state.base_speed.item()
    far = torch.tensor([[[-80.0, 0.0, -50.0]]])
    state = step_targets(state, far, _no_obstacles(), _flat_terrain(), ARENA, 1.0, cfg, gen)
    assert abs(state.vel.norm().item() - base) < 1e-5 and not state.evading.any()
    near = state.pos + torch.tensor([[[-45.0, 10.0, 0.0]]])
    state = step_targets(state, near, _no_obstacles(), _flat_terrain(), ARENA, 1.0, cfg, gen)
    assert state.evading.all()
    expected = min(base * cfg.evasive_speed_gain, cfg.evasive_speed_max_m_s)
    assert abs(state.vel.norm().item() - expected) < 1e-5


def test_evasion_ends_after_its_duration_and_waits_out_the_cooldown():
    state, cfg = _single("evasive", [0.0, 0.0, -50.0], 0.0, evasive_duration_s=10.0, evasive_cooldown_s=30.0)
    gen = torch.Generator().manual_seed(1)
    evading = []
    for _ in range(60):  # an AUV sits 30 m behind the whole time
        auv = state.pos - torch.tensor([[[30.0, 0.0, 0.0]]])
        state = step_targets(state, auv, _no_obstacles(), _flat_terrain(), ARENA, 1.0, cfg, gen)
        evading.append(bool(state.evading.item()))
    assert evading[:10] == [True] * 10
    assert evading[10:40] == [False] * 30
    assert evading[40]


def test_evasive_target_flees_away_from_the_auv():
    state, cfg = _single("evasive", [0.0, 0.0, -50.0], math.pi / 2)
    gen = torch.Generator().manual_seed(1)
    auv = torch.tensor([[[-30.0, 0.0, -50.0]]])  # to the west, target heading north
    for _ in range(18):  # a 90° turn at 6°/s takes 15 s; the evasion lasts 20 s
        state = step_targets(state, auv, _no_obstacles(), _flat_terrain(), ARENA, 1.0, cfg, gen)
    away = (state.pos - auv)[0, 0]
    assert state.evading.all()
    assert abs(state.heading.item() - math.atan2(away[1].item(), away[0].item())) < math.radians(5.0)


def test_waypoint_target_visits_its_waypoints_in_order():
    state, cfg = _single("waypoint", [0.0, 0.0, -50.0], 0.0, waypoint_count=3, speed_min_m_s=1.2, speed_max_m_s=1.2)
    gen = torch.Generator().manual_seed(1)
    visited = [0]
    for _ in range(3000):
        state = step_targets(state, torch.full((1, 1, 3), 1e4), _no_obstacles(), _flat_terrain(), ARENA, 1.0, cfg, gen)
        if state.waypoint_index.item() != visited[-1]:
            visited.append(state.waypoint_index.item())
        if len(visited) == 5:
            break
    assert visited == [0, 1, 2, 0, 1]


def test_random_turn_target_changes_heading_and_depth_inside_its_band():
    state, cfg = _single("random_turn", [0.0, 0.0, -50.0], 0.0, turn_interval_min_s=30.0, turn_interval_max_s=120.0)
    gen = torch.Generator().manual_seed(2)
    headings, depths = [], []
    for _ in range(600):
        state = step_targets(state, torch.full((1, 1, 3), 1e4), _no_obstacles(), _flat_terrain(), ARENA, 1.0, cfg, gen)
        headings.append(state.heading.item())
        depths.append(-state.pos[0, 0, 2].item())
    lo, hi = cfg.depth_band_m
    assert max(headings) - min(headings) > math.radians(30.0)
    assert lo - 1.0 <= min(depths) and max(depths) <= hi + 1.0 and max(depths) - min(depths) > 5.0


def test_target_heading_for_a_cylinder_goes_round_it():
    obstacles = Obstacles(
        center=torch.tensor([[[60.0, 2.0, -10.0]]]),
        radius=torch.tensor([[30.0]]),
        is_cylinder=torch.tensor([[True]]),
        active=torch.tensor([[True]]),
    )
    state, cfg = _single(
        "random_turn",
        [-60.0, 0.0, -50.0],
        0.0,
        speed_min_m_s=1.2,
        speed_max_m_s=1.2,
        turn_interval_min_s=1000.0,
        turn_interval_max_s=1000.0,
    )
    gen = torch.Generator().manual_seed(3)
    closest = float("inf")
    for _ in range(200):
        state = step_targets(state, torch.full((1, 1, 3), 1e4), obstacles, _flat_terrain(), ARENA, 1.0, cfg, gen)
        closest = min(closest, obstacles.signed_distance(state.pos).min().item())
    assert closest > cfg.collision_radius_m
    assert closest < cfg.obstacle_margin_m  # it did come close: the avoidance, not luck, kept it out
