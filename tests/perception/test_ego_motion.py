"""Ego-motion estimate: white Gaussian noise of the configured std, current = ground - water velocity."""

from __future__ import annotations

import torch

from samarl.perception.config import EgoMotionConfig
from samarl.perception.ego import ego_estimate


def _truth(n: int = 4000, agents: int = 5):
    g = torch.Generator().manual_seed(0)
    pos = torch.randn(n, agents, 3, generator=g) * 100.0
    vel_water = torch.randn(n, agents, 3, generator=g)
    vel_ground = vel_water + 0.3 * torch.randn(n, agents, 3, generator=g)
    return pos, vel_ground, vel_water


def test_noise_std_matches_config():
    cfg = EgoMotionConfig(position_std_m=1.0, velocity_std_m_s=0.02)
    pos, vg, vw = _truth()
    est = ego_estimate(pos, vg, vw, cfg, torch.Generator().manual_seed(1))
    for value, truth, std in ((est.pos, pos, 1.0), (est.vel_ground, vg, 0.02), (est.vel_water, vw, 0.02)):
        err = (value - truth).reshape(-1, 3)
        torch.testing.assert_close(err.std(0), torch.full((3,), std), rtol=0.03, atol=0)
        assert (err.mean(0).abs() < 4 * std / err.shape[0] ** 0.5).all()


def test_current_estimate_is_ground_minus_water_velocity():
    pos, vg, vw = _truth(200)
    est = ego_estimate(pos, vg, vw, EgoMotionConfig(), torch.Generator().manual_seed(2))
    torch.testing.assert_close(est.current, est.vel_ground - est.vel_water)
    err = (est.current - (vg - vw)).reshape(-1)
    assert abs(err.std() / (2**0.5 * EgoMotionConfig().velocity_std_m_s) - 1.0) < 0.1


def test_noiseless_config_returns_the_truth():
    pos, vg, vw = _truth(10)
    est = ego_estimate(
        pos, vg, vw, EgoMotionConfig(position_std_m=0.0, velocity_std_m_s=0.0), torch.Generator().manual_seed(3)
    )
    assert torch.equal(est.pos, pos) and torch.equal(est.current, vg - vw)
