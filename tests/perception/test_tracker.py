"""Constant-velocity Kalman filter: against filterpy, fusion, bearing EKF, masks and caps."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import ExtendedKalmanFilter, KalmanFilter

from samarl.perception.config import TrackerConfig
from samarl.perception.tracker import (
    TrackState,
    cv_transition,
    fuse_measurements,
    kf_predict,
    kf_update_bearing,
    kf_update_position,
    track_init,
)

B, N = 2, 3
DT = 0.7  # not 1, so every power of dt in F and Q matters
CFG = TrackerConfig(accel_noise_m_s2=0.3, init_velocity_std_m_s=1.5, max_position_std_m=1e6)


def _gen(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def _random_spd(shape: tuple[int, ...], dim: int, g: torch.Generator, scale: float = 1.0) -> torch.Tensor:
    a = torch.randn(*shape, dim, dim, generator=g, dtype=torch.float64)
    return scale * (a @ a.transpose(-1, -2) + 0.5 * torch.eye(dim, dtype=torch.float64))


def _initialised(g: torch.Generator, dtype=torch.float64) -> TrackState:
    """B x N tracks with random states and random SPD covariances."""
    track = TrackState.empty(B, N, dtype=dtype)
    track.x = torch.randn(B, N, 6, generator=g, dtype=torch.float64).to(dtype) * 10.0
    track.P = _random_spd((B, N), 6, g).to(dtype)
    track.initialised = torch.ones(B, N, dtype=torch.bool)
    return track


def test_empty_tracks_stay_empty_under_predict_and_update():
    track = TrackState.empty(B, N, dtype=torch.float64)
    track = kf_predict(track, DT, CFG)
    everywhere = torch.ones(B, N, dtype=torch.bool)
    track = kf_update_position(track, torch.ones(B, N, 3), torch.eye(3).expand(B, N, 3, 3), everywhere)
    assert not track.initialised.any()
    assert (track.x == 0).all() and (track.P == 0).all()
    torch.testing.assert_close(track.age_s, torch.full((B, N), DT, dtype=torch.float64))


def test_track_init_starts_only_masked_tracks_at_rest():
    g = _gen(0)
    old = _initialised(g)
    old.age_s += 7.0
    mask = torch.tensor([[True, False, True], [False, True, False]])
    pos = torch.randn(B, N, 3, generator=g, dtype=torch.float64)
    new = track_init(old, mask, pos, torch.full((B, N), 4.0, dtype=torch.float64), CFG)
    expected_P = torch.diag(torch.tensor([16.0] * 3 + [CFG.init_velocity_std_m_s**2] * 3, dtype=torch.float64))
    torch.testing.assert_close(new.x[mask], torch.cat((pos, torch.zeros_like(pos)), -1)[mask])
    torch.testing.assert_close(new.P[mask], expected_P.expand(int(mask.sum()), 6, 6))
    assert (new.age_s[mask] == 0).all() and new.initialised[mask].all()
    for field in ("x", "P", "age_s", "initialised"):
        assert torch.equal(getattr(new, field)[~mask], getattr(old, field)[~mask])


def test_track_init_takes_a_full_measurement_covariance():
    g = _gen(1)
    R = _random_spd((B, N), 3, g)
    new = track_init(
        TrackState.empty(B, N, dtype=torch.float64),
        torch.ones(B, N, dtype=torch.bool),
        torch.zeros(B, N, 3, dtype=torch.float64),
        1.0,
        CFG,
        pos_cov=R,
    )
    torch.testing.assert_close(new.P[..., :3, :3], R)
    assert (new.P[..., :3, 3:] == 0).all()


def test_cv_model_is_filterpy_discrete_white_noise_acceleration():
    F, Q = cv_transition(DT, torch.float64, torch.device("cpu"))
    eye, zero = np.eye(3), np.zeros((3, 3))
    np.testing.assert_allclose(F.numpy(), np.block([[eye, DT * eye], [zero, eye]]))
    np.testing.assert_allclose(Q.numpy(), Q_discrete_white_noise(2, dt=DT, var=1.0, block_size=3, order_by_dim=False))


def _simulate(steps: int, g: torch.Generator):
    """True CV trajectories [steps, B, N, 3], noisy measurements, their R [steps, B, N, 3, 3], valid masks."""
    pos = torch.randn(B, N, 3, generator=g, dtype=torch.float64) * 50.0
    vel = torch.randn(B, N, 3, generator=g, dtype=torch.float64)
    zs, Rs, valid = [], [], []
    for _ in range(steps):
        vel = vel + 0.3 * torch.randn(B, N, 3, generator=g, dtype=torch.float64)
        pos = pos + DT * vel
        R = _random_spd((B, N), 3, g, scale=2.0)
        noise = (torch.linalg.cholesky(R) @ torch.randn(B, N, 3, 1, generator=g, dtype=torch.float64))[..., 0]
        zs.append(pos + noise)
        Rs.append(R)
        valid.append(torch.rand(B, N, generator=g) > 0.3)
    return torch.stack(zs), torch.stack(Rs), torch.stack(valid)


def _filterpy_reference(z0, P0, zs, Rs, valid, b, n):
    """filterpy KalmanFilter run on track (b, n): states [steps, 6] and covariances [steps, 6, 6]."""
    kf = KalmanFilter(dim_x=6, dim_z=3)
    kf.x = np.concatenate([z0[b, n].numpy(), np.zeros(3)])
    kf.P = P0[b, n].numpy().copy()
    kf.F = np.block([[np.eye(3), DT * np.eye(3)], [np.zeros((3, 3)), np.eye(3)]])
    kf.Q = Q_discrete_white_noise(2, dt=DT, var=CFG.accel_noise_m_s2**2, block_size=3, order_by_dim=False)
    kf.H = np.hstack([np.eye(3), np.zeros((3, 3))])
    xs, Ps = [], []
    for k in range(zs.shape[0]):
        kf.predict()
        if valid[k, b, n]:
            kf.update(zs[k, b, n].numpy(), R=Rs[k, b, n].numpy())
        xs.append(kf.x.copy())
        Ps.append(kf.P.copy())
    return np.array(xs), np.array(Ps)


@pytest.mark.parametrize("dtype,atol_x,atol_P", [(torch.float64, 1e-9, 1e-9), (torch.float32, 2e-4, 2e-5)])
def test_kalman_filter_matches_filterpy_with_missed_measurements(dtype, atol_x, atol_P):
    """Positions ~100 m, covariances ~1-30 m^2: float32 keeps about 6 significant digits."""
    g = _gen(2)
    steps = 60
    z0 = torch.randn(B, N, 3, generator=g, dtype=torch.float64) * 50.0
    zs, Rs, valid = _simulate(steps, g)
    assert (~valid).any() and valid.any()
    track = track_init(TrackState.empty(B, N, dtype=dtype), torch.ones(B, N, dtype=torch.bool), z0.to(dtype), 5.0, CFG)
    P0 = track.P.double()
    ours_x, ours_P = [], []
    for k in range(steps):
        track = kf_predict(track, DT, CFG)
        track = kf_update_position(track, zs[k].to(dtype), Rs[k].to(dtype), valid[k])
        ours_x.append(track.x.double())
        ours_P.append(track.P.double())
    ours_x, ours_P = torch.stack(ours_x), torch.stack(ours_P)  # [steps, B, N, ...]
    for b in range(B):
        for n in range(N):
            ref_x, ref_P = _filterpy_reference(z0, P0, zs, Rs, valid, b, n)
            np.testing.assert_allclose(ours_x[:, b, n].numpy(), ref_x, rtol=0, atol=atol_x)
            np.testing.assert_allclose(ours_P[:, b, n].numpy(), ref_P, rtol=0, atol=atol_P)


def test_update_changes_only_valid_rows_and_resets_their_age():
    g = _gen(3)
    track = _initialised(g)
    track.age_s += 4.0
    valid = torch.tensor([[True, False, False], [False, True, True]])
    z = torch.randn(B, N, 3, generator=g, dtype=torch.float64)
    z[~valid] = float("nan")  # whatever invalid rows hold must not matter
    R = _random_spd((B, N), 3, g)
    new = kf_update_position(track, z, R, valid)
    assert (new.age_s[valid] == 0).all() and (new.age_s[~valid] == 4.0).all()
    assert torch.equal(new.x[~valid], track.x[~valid]) and torch.equal(new.P[~valid], track.P[~valid])
    assert not torch.equal(new.x[valid], track.x[valid])
    trace_drop = torch.diagonal(track.P - new.P, dim1=-2, dim2=-1).sum(-1)
    assert (trace_drop[valid] > 0).all()


def test_fused_update_equals_sequential_updates():
    g = _gen(4)
    S = 4
    track = _initialised(g)
    z = torch.randn(B, N, S, 3, generator=g, dtype=torch.float64) * 5.0
    R = _random_spd((B, N, S), 3, g)
    valid = torch.rand(B, N, S, generator=g) > 0.4
    valid[0, 0] = False  # a track with no measurement at all
    valid[0, 1] = True
    sequential = track
    for s in range(S):
        sequential = kf_update_position(sequential, z[:, :, s], R[:, :, s], valid[:, :, s])
    z_comb, R_comb, any_valid = fuse_measurements(z, R, valid)
    fused = kf_update_position(track, z_comb, R_comb, any_valid)
    assert torch.equal(any_valid, valid.any(-1))
    torch.testing.assert_close(fused.x, sequential.x, rtol=1e-9, atol=1e-9)
    torch.testing.assert_close(fused.P, sequential.P, rtol=1e-9, atol=1e-9)


def test_fusing_one_measurement_returns_it():
    g = _gen(5)
    z = torch.randn(B, N, 2, 3, generator=g, dtype=torch.float64)
    R = _random_spd((B, N, 2), 3, g)
    valid = torch.zeros(B, N, 2, dtype=torch.bool)
    valid[..., 1] = True
    z[..., 0, :] = float("nan")
    z_comb, R_comb, any_valid = fuse_measurements(z, R, valid)
    assert any_valid.all()
    torch.testing.assert_close(z_comb, z[..., 1, :])
    torch.testing.assert_close(R_comb, R[..., 1, :, :])


def _cross_and_along(P: torch.Tensor, observer: torch.Tensor, pos: torch.Tensor):
    """Horizontal variances across and along the line of sight from the observer."""
    los = pos[..., :2] - observer[..., :2]
    along = torch.nn.functional.normalize(los, dim=-1)
    across = torch.stack((-along[..., 1], along[..., 0]), dim=-1)
    Pxy = P[..., :2, :2]
    var = lambda u: (u[..., None, :] @ Pxy @ u[..., :, None])[..., 0, 0]  # noqa: E731
    return var(across), var(along)


def test_bearing_update_reduces_cross_range_variance_only():
    track = TrackState.empty(B, N, dtype=torch.float64)
    g = _gen(6)
    pos = torch.randn(B, N, 3, generator=g, dtype=torch.float64) * 100.0
    track = track_init(track, torch.ones(B, N, dtype=torch.bool), pos, 20.0, CFG)
    observer = torch.zeros(B, N, 3, dtype=torch.float64)
    true_bearing = torch.atan2(pos[..., 1], pos[..., 0]) + 0.01
    new = kf_update_bearing(track, observer, true_bearing, math.radians(3.0), torch.ones(B, N, dtype=torch.bool))
    cross0, along0 = _cross_and_along(track.P, observer, track.pos)
    cross1, along1 = _cross_and_along(new.P, observer, track.pos)
    assert (cross1 < 0.5 * cross0).all()
    torch.testing.assert_close(along1, along0)  # isotropic prior: the bearing says nothing about range
    assert (new.age_s == 0).all()


def test_bearing_innovation_is_wrapped():
    track = TrackState.empty(1, 1, dtype=torch.float64)
    pos = torch.tensor([[[-100.0, 1.0, 0.0]]], dtype=torch.float64)  # bearing just below +pi
    track = track_init(track, torch.ones(1, 1, dtype=torch.bool), pos, 20.0, CFG)
    measured = torch.tensor([[-math.pi + 0.005]], dtype=torch.float64)  # just past -pi: 0.015 rad away
    new = kf_update_bearing(
        track,
        torch.zeros(1, 1, 3, dtype=torch.float64),
        measured,
        math.radians(1.0),
        torch.ones(1, 1, dtype=torch.bool),
    )
    assert (new.pos - track.pos).norm() < 3.0  # an unwrapped 2 pi innovation would throw it hundreds of metres
    assert new.pos[0, 0, 1] < track.pos[0, 0, 1]  # moved towards the measured bearing, south of the x axis


def test_bearing_update_matches_filterpy_ekf():
    g = _gen(7)
    track = _initialised(g)
    observer = torch.randn(B, N, 3, generator=g, dtype=torch.float64) * 30.0
    bearing = torch.rand(B, N, generator=g, dtype=torch.float64) * 2 * math.pi - math.pi
    sigma = 0.05
    new = kf_update_bearing(track, observer, bearing, sigma, torch.ones(B, N, dtype=torch.bool))
    for b in range(B):
        for n in range(N):
            o = observer[b, n].numpy()
            ekf = ExtendedKalmanFilter(dim_x=6, dim_z=1)
            ekf.x = track.x[b, n].numpy().reshape(6, 1).copy()
            ekf.P = track.P[b, n].numpy().copy()

            def hx(x, o=o):
                return np.array([[math.atan2(x[1, 0] - o[1], x[0, 0] - o[0])]])

            def jac(x, o=o):
                dx, dy = x[0, 0] - o[0], x[1, 0] - o[1]
                rho2 = dx * dx + dy * dy
                return np.array([[-dy / rho2, dx / rho2, 0, 0, 0, 0]])

            def residual(a, b_):
                return (a - b_ + math.pi) % (2 * math.pi) - math.pi

            ekf.update(np.array([[bearing[b, n].item()]]), jac, hx, R=np.array([[sigma**2]]), residual=residual)
            np.testing.assert_allclose(new.x[b, n].numpy(), ekf.x[:, 0], rtol=1e-9, atol=1e-9)
            np.testing.assert_allclose(new.P[b, n].numpy(), ekf.P, rtol=1e-9, atol=1e-9)


def test_position_std_is_capped_and_covariance_stays_positive():
    cfg = TrackerConfig(max_position_std_m=50.0, accel_noise_m_s2=0.5)
    track = track_init(TrackState.empty(B, N), torch.ones(B, N, dtype=torch.bool), torch.zeros(B, N, 3), 5.0, cfg)
    for _ in range(300):
        track = kf_predict(track, 1.0, cfg)
    pos_std = torch.diagonal(track.P[..., :3, :3], dim1=-2, dim2=-1).sqrt()
    assert (pos_std <= 50.0 * (1 + 1e-5)).all() and (pos_std > 49.0).all()
    assert (torch.linalg.eigvalsh(track.P.double()) > -1e-6).all()
    torch.testing.assert_close(track.age_s, torch.full((B, N), 300.0))


def test_track_state_resets_a_subset_of_environments():
    g = _gen(8)
    track = _initialised(g)
    index = torch.tensor([1])
    track.assign_(index, TrackState.empty(1, N, dtype=torch.float64))
    assert not track.initialised[1].any() and track.initialised[0].all()
    assert (track.P[1] == 0).all()


def test_float32_filter_stays_symmetric_positive_definite():
    g = _gen(9)
    zs, Rs, valid = _simulate(200, g)
    track = track_init(TrackState.empty(B, N), torch.ones(B, N, dtype=torch.bool), zs[0].float(), 5.0, CFG)
    for k in range(200):
        track = kf_predict(track, DT, CFG)
        track = kf_update_position(track, zs[k].float(), Rs[k].float() * 1e-4, valid[k])  # very precise fixes
    assert torch.equal(track.P, track.P.transpose(-1, -2))
    assert (torch.linalg.eigvalsh(track.P) > 0).all()
