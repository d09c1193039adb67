import math

import torch

from samarl.world.config import CurrentConfig
from samarl.world.currents import LAMB_OSEEN_PEAK_RADIUS, OceanCurrent

ARENA = 600.0


def _current(seed: int = 0, num_envs: int = 1, **kw) -> OceanCurrent:
    return OceanCurrent.sample(CurrentConfig(**kw), ARENA, num_envs, torch.Generator().manual_seed(seed), "cpu")


def test_lamb_oseen_vortex_peaks_at_the_configured_speed_near_1_12_core_radii():
    cur = _current(
        max_speed_m_s=0.0,
        mean_speed_m_s=0.0,
        vortex_count=1,
        vortex_peak_speed_m_s=0.6,
        vortex_core_radius_m=60.0,
        shear_per_100m=0.0,
    )
    r = torch.linspace(1.0, 300.0, 3000)
    pos = torch.zeros(1, r.numel(), 3)
    pos[0, :, :2] = cur.vortex_pos[0, 0] + torch.stack([r, torch.zeros_like(r)], dim=-1)
    speed = cur.velocity_at(pos)[0].norm(dim=-1)
    peak = speed.argmax()
    assert abs(speed[peak].item() - 0.6) < 1e-3
    assert abs(r[peak].item() / 60.0 - 1.12) < 0.01
    assert abs(LAMB_OSEEN_PEAK_RADIUS - 1.1209) < 1e-3


def test_vortex_swirl_is_tangential():
    cur = _current(max_speed_m_s=0.0, mean_speed_m_s=0.0, vortex_count=1, shear_per_100m=0.0)
    offset = torch.tensor([40.0, -25.0])
    pos = torch.zeros(1, 1, 3)
    pos[0, 0, :2] = cur.vortex_pos[0, 0] + offset
    v = cur.velocity_at(pos)[0, 0]
    assert abs(torch.dot(v[:2], offset).item()) < 1e-5 and v.norm() > 0.1 and v[2] == 0


def test_background_speed_stays_within_zero_and_v_max():
    # Noise far larger than the band, so only the saturation keeps the speed inside it.
    cur = _current(num_envs=64, max_speed_m_s=0.5, mean_speed_m_s=0.3, speed_noise_m_s=1.0, time_constant_s=20.0)
    gen = torch.Generator().manual_seed(1)
    seen = []
    for _ in range(300):
        cur = cur.step(1.0, gen)
        seen.append(cur.speed)
    speeds = torch.stack(seen)
    assert speeds.min() >= 0.0 and speeds.max() <= 0.5
    assert (speeds == 0.0).any() and (speeds == 0.5).any()


def test_gauss_markov_speed_has_the_configured_mean_and_spread():
    cur = _current(num_envs=256, max_speed_m_s=10.0, mean_speed_m_s=5.0, speed_noise_m_s=0.2, time_constant_s=5.0)
    gen = torch.Generator().manual_seed(2)
    seen = []
    for _ in range(200):
        cur = cur.step(1.0, gen)
        seen.append(cur.speed)
    speeds = torch.stack(seen)
    assert abs(speeds.mean().item() - 5.0) < 0.01
    assert abs(speeds.std().item() - 0.2 / math.sqrt(2.0)) < 0.01  # stationary std noise/√2
    lag = torch.corrcoef(torch.stack([speeds[:-5].flatten(), speeds[5:].flatten()]))[0, 1].item()
    assert abs(lag - math.exp(-1.0)) < 0.05  # correlation e^{-dt/T} after one time constant


def test_current_weakens_with_depth_by_the_shear():
    cur = _current(max_speed_m_s=0.4, mean_speed_m_s=0.4, speed_noise_m_s=0.0, shear_per_100m=0.3)
    pos = torch.tensor([[[0.0, 0.0, 0.0], [0.0, 0.0, -100.0], [0.0, 0.0, -500.0]]])
    speed = cur.velocity_at(pos)[0].norm(dim=-1)
    assert torch.allclose(speed, torch.tensor([0.4, 0.28, 0.0]), atol=1e-6)


def test_vortices_drift_but_stay_inside_the_arena():
    cur = _current(num_envs=8, vortex_count=3, vortex_drift_m_s=2.0)
    start = cur.vortex_pos.clone()
    gen = torch.Generator().manual_seed(3)
    for _ in range(500):
        cur = cur.step(1.0, gen)
        assert cur.vortex_pos.abs().max() <= ARENA / 2
    assert (cur.vortex_pos - start).norm(dim=-1).min() > 1.0


def test_gusts_vary_the_background_at_the_configured_strength():
    cur = _current(num_envs=512, gust_speed_m_s=0.1, gust_time_constant_s=2.0)
    gen = torch.Generator().manual_seed(4)
    for _ in range(20):
        cur = cur.step(1.0, gen)
    assert abs(cur.gust.std().item() - 0.1) < 0.01


def test_same_seed_gives_the_same_current():
    a = _current(seed=5, vortex_count=3).step(1.0, torch.Generator().manual_seed(9))
    b = _current(seed=5, vortex_count=3).step(1.0, torch.Generator().manual_seed(9))
    pos = torch.randn(1, 10, 3, generator=torch.Generator().manual_seed(0)) * 100
    assert torch.equal(a.velocity_at(pos), b.velocity_at(pos))
