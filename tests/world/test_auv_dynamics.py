import math

import torch

from samarl.world.auv import AUVState, auv_step, body_axis, particle_step
from samarl.world.config import AUVConfig

DT = 0.2


def _rest(n: int = 1) -> AUVState:
    return AUVState.at_rest(torch.tensor([[[0.0, 0.0, -40.0]] * n]))


def test_full_thrust_in_still_water_settles_at_top_speed():
    cfg = AUVConfig()
    state, zero = _rest(), torch.zeros(1, 1)
    for _ in range(300):  # 60 s, many time constants of the surge dynamics
        state = auv_step(state, zero + cfg.max_thrust_n, zero, zero, torch.zeros(1, 1, 3), DT, cfg)
    assert abs(state.surge.item() - 2.5) <= 0.2
    assert torch.allclose(state.vel_ground[0, 0], torch.tensor([state.surge.item(), 0.0, 0.0]))


def test_stopped_auv_moves_with_the_current():
    cfg = AUVConfig()
    current = torch.tensor([[[0.3, -0.2, 0.0]]])
    state, zero = _rest(), torch.zeros(1, 1)
    state = auv_step(state, zero, zero, zero, current, DT, cfg)
    assert torch.allclose(state.vel_ground, current)
    assert torch.allclose(state.pos, torch.tensor([[[0.0, 0.0, -40.0]]]) + DT * current)


def test_unpowered_auv_coasts_down_to_the_current():
    cfg = AUVConfig()
    current = torch.tensor([[[0.3, -0.2, 0.0]]])
    state = _rest()
    state.surge[:] = 1.5
    zero = torch.zeros(1, 1)
    speeds = []
    for _ in range(1000):  # 200 s
        state = auv_step(state, zero, zero, zero, current, DT, cfg)
        speeds.append(state.surge.item())
    assert all(b <= a for a, b in zip(speeds, speeds[1:]))  # drag only slows it
    assert (state.vel_ground - current).norm() < 0.05


def test_yaw_rate_never_exceeds_its_limit_under_max_torque():
    cfg = AUVConfig()
    state, zero = _rest(), torch.zeros(1, 1)
    limit = math.radians(cfg.max_yaw_rate_deg_s)
    rates = []
    for _ in range(200):
        state = auv_step(state, zero + 20.0, zero + cfg.max_yaw_torque_n_m, zero, torch.zeros(1, 1, 3), DT, cfg)
        rates.append(state.yaw_rate.abs().item())
    assert max(rates) <= limit + 1e-6
    assert max(rates) > 0.99 * limit  # the torque is enough to reach it


def test_pitch_stays_within_its_limit_under_max_torque():
    cfg = AUVConfig()
    limit = math.radians(cfg.max_pitch_deg)
    for sign in (1.0, -1.0):
        state, zero = _rest(), torch.zeros(1, 1)
        pitches = []
        for _ in range(200):
            state = auv_step(
                state, zero + 20.0, zero, zero + sign * cfg.max_pitch_torque_n_m, torch.zeros(1, 1, 3), DT, cfg
            )
            pitches.append(state.pitch.item())
        assert max(abs(p) for p in pitches) <= limit + 1e-6
        assert abs(pitches[-1]) > 0.99 * limit


def test_restoring_moment_levels_an_unpowered_pitched_hull():
    cfg = AUVConfig()
    state, zero = _rest(), torch.zeros(1, 1)
    state.pitch[:] = math.radians(20.0)
    for _ in range(500):
        state = auv_step(state, zero, zero, zero, torch.zeros(1, 1, 3), DT, cfg)
    assert abs(state.pitch.item()) < math.radians(1.0)


def test_climbing_auv_rises_along_its_body_axis():
    cfg = AUVConfig()
    state = _rest()
    state.surge[:] = 2.0
    state.pitch[:] = math.radians(20.0)
    state.yaw[:] = math.radians(90.0)
    zero = torch.zeros(1, 1)
    new = auv_step(state, zero + 24.4, zero, zero + 2.44, torch.zeros(1, 1, 3), DT, cfg)
    direction = new.vel_water[0, 0] / new.vel_water[0, 0].norm()
    assert torch.allclose(direction, body_axis(new.yaw, new.pitch)[0, 0], atol=1e-6)
    assert new.vel_ground[0, 0, 2] > 0.6 and new.vel_ground[0, 0, 1] > 1.8


def test_auv_step_is_stable_with_large_inputs_at_the_substep():
    cfg = AUVConfig()
    gen = torch.Generator().manual_seed(0)
    state = AUVState.at_rest(torch.zeros(64, 4, 3))
    for _ in range(500):
        rnd = lambda: torch.rand(64, 4, generator=gen) * 2 - 1  # noqa: E731
        state = auv_step(
            state,
            rnd() * cfg.max_thrust_n,
            rnd() * cfg.max_yaw_torque_n_m,
            rnd() * cfg.max_pitch_torque_n_m,
            torch.zeros(64, 4, 3),
            DT,
            cfg,
        )
    assert torch.isfinite(state.pos).all() and state.surge.abs().max() < cfg.max_speed_m_s + 0.2


def test_particle_respects_speed_and_acceleration_limits():
    cfg = AUVConfig(dynamics="particle")
    gen = torch.Generator().manual_seed(0)
    state = AUVState.at_rest(torch.zeros(8, 3, 3))
    current = torch.full((8, 3, 3), 0.2)
    for _ in range(200):
        cmd = (torch.rand(8, 3, 3, generator=gen) * 2 - 1) * 6.0  # demands far beyond the limits
        new = particle_step(state, cmd, current, DT, cfg)
        accel = (new.vel_water - state.vel_water).norm(dim=-1) / DT
        assert accel.max() <= cfg.max_accel_m_s2 + 1e-5
        assert new.vel_water.norm(dim=-1).max() <= cfg.max_speed_m_s + 1e-5
        assert torch.allclose(new.vel_ground, new.vel_water + current)
        state = new


def test_particle_reaches_its_command_and_faces_along_its_velocity():
    cfg = AUVConfig(dynamics="particle")
    state = AUVState.at_rest(torch.zeros(1, 1, 3))
    cmd = torch.tensor([[[-1.0, 1.0, 0.5]]])
    for _ in range(30):
        state = particle_step(state, cmd, torch.zeros(1, 1, 3), DT, cfg)
    assert torch.allclose(state.vel_water, cmd, atol=1e-5)
    assert abs(state.yaw.item() - math.radians(135.0)) < 1e-5
    assert abs(state.pitch.item() - math.atan2(0.5, math.sqrt(2.0))) < 1e-5
    assert torch.allclose(body_axis(state.yaw, state.pitch) * state.surge[..., None], state.vel_water, atol=1e-5)
