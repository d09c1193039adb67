"""Active and passive sonar: detection curve, measurement noise, converted covariance, masks."""

from __future__ import annotations

import math

import pytest
import torch

from samarl.env.config import load_config
from samarl.perception.config import ActiveSonarConfig, PassiveSonarConfig
from samarl.perception.sonar import (
    active_sonar,
    detection_probability,
    passive_sonar,
    polar_to_cartesian,
    transmission_loss_db,
    wrap_angle,
)

CALM = ActiveSonarConfig()


def _gen(seed: int = 0) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def _range_at_pd(cfg: ActiveSonarConfig, pd: float) -> float:
    """Range [m] where the detection curve crosses pd, on a 0.1 m grid."""
    r = torch.arange(1.0, cfg.max_range_m, 0.1, dtype=torch.float64)
    return float(r[(detection_probability(r, cfg) >= pd).nonzero().max()])


def _targets_at(ranges_m: list[float], batch: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Observer at the origin [batch, 1, 3]; targets [batch, M, 3] at the given ranges, spread in direction."""
    m = len(ranges_m)
    az = torch.linspace(-3.0, 3.0, m)
    el = torch.linspace(-0.4, 0.4, m)
    r = torch.tensor(ranges_m)
    tgt = polar_to_cartesian(r, az, el)  # [M, 3]
    return torch.zeros(batch, 1, 3), tgt.expand(batch, m, 3).clone()


def test_transmission_loss_is_spherical_spreading_plus_thorp():
    f = 100.0
    thorp = 0.11 * f**2 / (1 + f**2) + 44 * f**2 / (4100 + f**2) + 2.75e-4 * f**2 + 0.003  # Thorp, dB/km
    r = torch.tensor([10.0, 1000.0])
    expected = torch.tensor([20.0 + thorp * 0.01, 60.0 + thorp])
    torch.testing.assert_close(transmission_loss_db(r, f), expected, atol=1e-4, rtol=0)


def test_calm_detection_curve_meets_calibration_tolerance():
    pd = detection_probability(torch.tensor([100.0, 180.0, 250.0, 300.0], dtype=torch.float64), CALM)
    assert pd[0] >= 0.95
    assert abs(pd[1] - 0.5) <= 0.02
    assert pd[2] <= 0.05
    assert pd[3] <= 0.005


def test_detection_probability_falls_with_range():
    pd = detection_probability(torch.linspace(1.0, 399.0, 400), CALM)
    assert (pd[1:] <= pd[:-1]).all()
    assert pd[0] > 0.999


def test_nothing_is_detected_beyond_the_receiver_window():
    loud = CALM.model_copy(update={"source_level_db": 260.0})
    r = torch.tensor([loud.max_range_m - 1.0, loud.max_range_m + 1.0])
    pd = detection_probability(r, loud)
    assert pd[0] > 0.99 and pd[1] == 0.0


def test_interfered_preset_shortens_the_detection_curve():
    calm = load_config("4v2-calm").perception.active
    interfered = load_config("4v2-interfered").perception.active
    assert _range_at_pd(calm, 0.5) - _range_at_pd(interfered, 0.5) >= 25.0
    assert _range_at_pd(calm, 0.9) - _range_at_pd(interfered, 0.9) >= 25.0
    assert detection_probability(torch.tensor([180.0]), interfered) <= 0.2


def test_bearing_and_elevation_follow_the_world_frame():
    cfg = CALM.model_copy(
        update={"sigma_range_m": 0.0, "sigma_range_frac": 0.0, "sigma_bearing_deg": 0.0, "sigma_elevation_deg": 0.0}
    )
    obs = torch.tensor([[[10.0, 20.0, -30.0]]])  # [1, 1, 3]
    tgt = obs[:, 0:1] + torch.tensor([[[0.0, 50.0, 0.0], [-40.0, 0.0, 30.0]]])  # [1, 2, 3]: north; west and up
    det = active_sonar(obs, tgt, cfg, _gen())
    assert det.detected.all()
    torch.testing.assert_close(det.bearing[0, 0], torch.tensor([math.pi / 2, -math.pi]), atol=1e-6, rtol=0)
    torch.testing.assert_close(det.elevation[0, 0], torch.tensor([0.0, math.atan2(30.0, 40.0)]), atol=1e-6, rtol=0)
    torch.testing.assert_close(det.range_m[0, 0], torch.tensor([50.0, 50.0]))
    torch.testing.assert_close(det.rel_pos[0, 0], tgt[0] - obs[0], atol=1e-4, rtol=0)


def test_empirical_detection_rate_matches_detection_probability():
    ranges = [100.0, 150.0, 180.0, 210.0, 250.0]
    n = 20000
    obs, tgt = _targets_at(ranges, n)
    det = active_sonar(obs, tgt, CALM, _gen(1))
    rate = det.detected[:, 0].float().mean(0)
    pd = detection_probability(torch.tensor(ranges), CALM)
    tol = 4.0 * torch.sqrt(pd * (1 - pd) / n) + 1e-3
    assert ((rate - pd).abs() <= tol).all(), (rate, pd)


def _errors(cfg: ActiveSonarConfig, n: int = 20000, r: float = 80.0, seed: int = 2):
    """Measurement errors [3, n] (range, bearing, elevation) of n pings at one target; loud, so P_d = 1."""
    obs = torch.zeros(n, 1, 3)
    tgt = polar_to_cartesian(torch.tensor(r), torch.tensor(0.7), torch.tensor(0.2)).expand(n, 1, 3)
    det = active_sonar(obs, tgt, cfg.model_copy(update={"source_level_db": 260.0}), _gen(seed))
    assert det.detected.all()
    d = det.range_m[:, 0, 0] - r, wrap_angle(det.bearing[:, 0, 0] - 0.7), det.elevation[:, 0, 0] - 0.2
    return torch.stack(d)


def test_measurement_noise_std_matches_config():
    err = _errors(CALM)
    expected = torch.tensor(
        [
            CALM.sigma_range_m + CALM.sigma_range_frac * 80.0,
            math.radians(CALM.sigma_bearing_deg),
            math.radians(CALM.sigma_elevation_deg),
        ]
    )
    torch.testing.assert_close(err.std(dim=1), expected, rtol=0.03, atol=0)
    assert (err.mean(dim=1).abs() <= 4 * expected / math.sqrt(err.shape[1])).all()


def test_noise_scale_two_doubles_every_measurement_std():
    calm = _errors(CALM).std(dim=1)
    doubled = _errors(CALM.model_copy(update={"noise_scale": 2.0}), seed=3).std(dim=1)
    torch.testing.assert_close(doubled / calm, torch.full((3,), 2.0), rtol=0.04, atol=0)


@pytest.mark.parametrize("noise_scale", [1.0, 2.0])
def test_converted_covariance_is_consistent(noise_scale):
    """NEES = e^T R^-1 e of the converted measurement averages 3, its dimension (Bar-Shalom 2001)."""
    cfg = CALM.model_copy(update={"noise_scale": noise_scale})
    ranges = [40.0, 90.0, 140.0]
    n = 8000
    obs, tgt = _targets_at(ranges, n)
    cfg = cfg.model_copy(update={"source_level_db": 260.0})  # detect every ping
    det = active_sonar(obs.double(), tgt.double(), cfg, _gen(4))
    e = det.rel_pos[:, 0] - (tgt.double() - obs.double())  # [n, M, 3]
    nees = (e[..., None, :] @ torch.linalg.solve(det.rel_cov[:, 0], e[..., None]))[..., 0, 0]
    mean = nees.mean(dim=0)
    assert ((mean - 3.0).abs() < 0.15).all(), mean


def test_dead_observers_never_detect():
    n = 500
    obs = torch.randn(n, 4, 3) * 20.0
    tgt = torch.randn(n, 3, 3) * 20.0
    alive = torch.rand(n, 4, generator=_gen(5)) < 0.5
    cfg = CALM.model_copy(update={"clutter_rate": 2.0})
    det = active_sonar(obs, tgt, cfg, _gen(6), alive=alive)
    assert not det.detected[~alive].any()
    assert det.detected[alive].float().mean() > 0.9


def test_blocked_paths_are_never_detected():
    n = 500
    obs = torch.randn(n, 4, 3) * 20.0
    tgt = torch.randn(n, 3, 3) * 20.0
    blocked = torch.rand(n, 4, 3, generator=_gen(7)) < 0.5
    det = active_sonar(obs, tgt, CALM, _gen(8), blocked=blocked)
    assert not det.detected[blocked].any()
    assert det.detected[~blocked].float().mean() > 0.9


def test_clutter_fills_missed_slots_at_the_configured_rate():
    lam, m, n = 1.5, 3, 20000
    cfg = CALM.model_copy(update={"clutter_rate": lam})
    obs = torch.zeros(n, 1, 3)
    tgt = torch.tensor([[500.0, 0.0, 0.0], [0.0, 600.0, 0.0], [0.0, 0.0, -700.0]]).expand(n, m, 3)  # out of window
    det = active_sonar(obs, tgt, cfg, _gen(9))
    assert torch.equal(det.detected, det.is_clutter)
    per_ping = det.detected.float().sum(-1).mean()
    expected = m * (1.0 - math.exp(-lam / m))
    assert abs(per_ping - expected) < 0.03
    r = det.range_m[det.detected]
    assert r.min() >= 0.0 and r.max() <= cfg.max_range_m
    assert abs(r.mean() - cfg.max_range_m / 2) < 5.0


def test_true_echo_wins_over_clutter():
    cfg = CALM.model_copy(update={"clutter_rate": 5.0, "source_level_db": 260.0})
    obs, tgt = _targets_at([50.0, 100.0], 200)
    det = active_sonar(obs, tgt, cfg, _gen(10))
    assert det.detected.all() and not det.is_clutter.any()


def test_undetected_slots_hold_no_information():
    obs, tgt = _targets_at([150.0, 200.0, 240.0], 300)
    det = active_sonar(obs, tgt, CALM, _gen(11))
    missed = ~det.detected
    assert missed.any()
    for field in (det.range_m, det.bearing, det.elevation):
        assert (field[missed] == 0).all()
    assert (det.rel_pos[missed] == 0).all()
    assert torch.equal(det.rel_cov[missed], torch.eye(3).expand(int(missed.sum()), 3, 3))


def test_same_seed_gives_the_same_ping():
    obs, tgt = _targets_at([100.0, 180.0], 50)
    cfg = CALM.model_copy(update={"clutter_rate": 0.5})
    a, b = active_sonar(obs, tgt, cfg, _gen(12)), active_sonar(obs, tgt, cfg, _gen(12))
    assert torch.equal(a.detected, b.detected) and torch.equal(a.rel_pos, b.rel_pos)


def test_passive_sonar_bearing_noise_and_detection_rate():
    cfg = PassiveSonarConfig()
    n = 20000
    obs = torch.zeros(n, 1, 3)
    tgt = torch.tensor([[[-200.0, -100.0, 20.0], [cfg.max_range_m + 10.0, 0.0, 0.0]]]).expand(n, 2, 3)
    det = passive_sonar(obs, tgt, cfg, _gen(13))
    assert not det.detected[:, 0, 1].any()
    rate = det.detected[:, 0, 0].float().mean()
    assert abs(rate - cfg.detection_probability) < 4 * math.sqrt(0.16 / n)
    err = wrap_angle(det.bearing[:, 0, 0][det.detected[:, 0, 0]] - math.atan2(-100.0, -200.0))
    assert abs(err.std() / math.radians(cfg.sigma_bearing_deg) - 1.0) < 0.03


def test_passive_sonar_respects_masks_and_switch():
    n = 300
    obs = torch.randn(n, 3, 3) * 20.0
    tgt = torch.randn(n, 2, 3) * 20.0
    alive = torch.rand(n, 3, generator=_gen(14)) < 0.5
    blocked = torch.rand(n, 3, 2, generator=_gen(15)) < 0.5
    det = passive_sonar(obs, tgt, PassiveSonarConfig(), _gen(16), alive=alive, blocked=blocked)
    assert not det.detected[~alive].any() and not det.detected[blocked].any()
    assert det.detected.any()
    off = passive_sonar(obs, tgt, PassiveSonarConfig(enabled=False), _gen(16))
    assert not off.detected.any()


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_sonar_runs_on_the_gpu():
    dev = torch.device("cuda")
    obs, tgt = _targets_at([100.0, 180.0], 64)
    g = torch.Generator(device=dev).manual_seed(0)
    det = active_sonar(obs.to(dev), tgt.to(dev), CALM.model_copy(update={"clutter_rate": 1.0}), g)
    assert det.rel_cov.device.type == "cuda" and det.detected.any()
    pas = passive_sonar(obs.to(dev), tgt.to(dev), PassiveSonarConfig(), g)
    assert pas.bearing.device.type == "cuda"
