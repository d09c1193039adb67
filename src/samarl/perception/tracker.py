"""Constant-velocity Kalman filter, one track per AUV (of its assigned target), batched over [B, N].

State x = (p_x, p_y, p_z, v_x, v_y, v_z) in the world frame [B, N, 6], covariance P [B, N, 6, 6].
Every function returns a new `TrackState`; rows that a mask leaves out keep their values exactly.
Rows with `initialised = False` hold no estimate (x = 0, P = 0): predict and update leave them
alone until `track_init` starts them, and their age counts the time since the last reset.

Sources: Bar-Shalom, Li & Kirubarajan, *Estimation with Applications to Tracking and
Navigation* (2001): the CV model and its discrete white-noise-acceleration Q (§6.3.2), the
Kalman update in Joseph form (ch. 5), the information form of independent measurements (ch. 7),
the extended Kalman filter (ch. 10).
"""

from __future__ import annotations

import dataclasses

import torch

from samarl.perception.config import TrackerConfig
from samarl.tensorstate import TensorState
from samarl.world.tensorops import as_float, channels_first, channels_last, gt, select, wrap_angle


@dataclasses.dataclass
class TrackState(TensorState):
    x: torch.Tensor  # [B, N, 6] position and velocity estimate, world frame
    P: torch.Tensor  # [B, N, 6, 6] its covariance
    age_s: torch.Tensor  # [B, N] time since the last measurement update
    initialised: torch.Tensor  # [B, N] bool

    @classmethod
    def empty(
        cls, num_envs: int, n_agents: int, device: torch.device | str | None = None, dtype: torch.dtype = torch.float32
    ) -> "TrackState":
        """B x N tracks that hold no estimate yet."""
        return cls(
            x=torch.zeros(num_envs, n_agents, 6, dtype=dtype, device=device),
            P=torch.zeros(num_envs, n_agents, 6, 6, dtype=dtype, device=device),
            age_s=torch.zeros(num_envs, n_agents, dtype=dtype, device=device),
            initialised=torch.zeros(num_envs, n_agents, dtype=torch.bool, device=device),
        )

    @property
    def pos(self) -> torch.Tensor:
        """[B, N, 3] estimated position."""
        return self.x[..., :3]

    @property
    def vel(self) -> torch.Tensor:
        """[B, N, 3] estimated velocity."""
        return self.x[..., 3:]

    @property
    def position_std_m(self) -> torch.Tensor:
        """[B, N] RMS per-axis position std, sqrt(trace(P_pos) / 3)."""
        return (torch.diagonal(self.P[..., :3, :3], dim1=-2, dim2=-1).sum(-1) / 3.0).clamp_min(0.0).sqrt()


def _symmetric(P: torch.Tensor) -> torch.Tensor:
    return 0.5 * (P + P.transpose(-1, -2))


# The filter's algebra runs channel-first: x as [6, B, N] and P as [6, 6, B, N] (views of the
# fields, see `samarl.world.tensorops.channels_first`), so every block product is a handful of
# elementwise operations over contiguous [B, N] rows, and no batched 6 x 6 matmul runs. P is
# stored channel-first and exposed as the usual [B, N, 6, 6] view; x is stored as [B, N, 6].
def _x_cf(track: TrackState) -> torch.Tensor:
    return channels_first(track.x, 1)


def _P_cf(track: TrackState) -> torch.Tensor:
    return channels_first(track.P, 2)


def _diag_(block: torch.Tensor, value: torch.Tensor) -> None:
    """In place: add `value` [B, N] to the diagonal of a channel-first block [3, 3, B, N]."""
    block.diagonal(dim1=0, dim2=1).add_(value.unsqueeze(-1))


def _matmul_cf(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """[I, K, B, N] @ [K, J, B, N] -> [I, J, B, N], as K broadcast products."""
    out = a[:, 0, None] * b[None, 0]
    for k in range(1, a.shape[1]):
        out.addcmul_(a[:, k, None], b[None, k])
    return out


def _inverse_cf(S: torch.Tensor) -> torch.Tensor:
    """Inverse of channel-first [3, 3, ...] matrices by the adjugate (see `inverse_3x3`)."""
    (a, b, c), (d, e, f), (g, h, i) = S[0], S[1], S[2]
    A, B, C = e * i - f * h, f * g - d * i, d * h - e * g
    inv_det = 1.0 / (a * A + b * B + c * C)
    adj = torch.stack(
        (A, c * h - b * i, b * f - c * e, B, a * i - c * g, c * d - a * f, C, b * g - a * h, a * e - b * d)
    )
    return (adj * inv_det).view(3, 3, *S.shape[2:])


def track_init(
    track: TrackState,
    mask: torch.Tensor,
    pos: torch.Tensor,
    pos_std: torch.Tensor | float,
    cfg: TrackerConfig,
    pos_cov: torch.Tensor | None = None,
) -> TrackState:
    """Start the tracks of `mask` [B, N] at `pos` [B, N, 3], velocity 0.

    Position covariance pos_std^2 I (pos_std [B, N] or a float) or, if given, `pos_cov`
    [B, N, 3, 3] (a converted sonar measurement's); velocity std `init_velocity_std_m_s` per axis,
    uncorrelated with the position; age 0.
    """
    dtype, device = track.x.dtype, track.x.device
    m = as_float(mask, dtype)
    P = torch.zeros((6, 6, *mask.shape), dtype=dtype, device=device)
    if pos_cov is None:
        std = torch.as_tensor(pos_std, dtype=dtype, device=device).expand(mask.shape)
        _diag_(P[:3, :3], std * std)
    else:
        P[:3, :3] = channels_first(pos_cov.to(dtype), 2)
    _diag_(P[3:, 3:], torch.full(mask.shape, cfg.init_velocity_std_m_s**2, dtype=dtype, device=device))
    x = torch.zeros((6, *mask.shape), dtype=dtype, device=device)
    x[:3] = channels_first(pos.to(dtype), 1)
    return TrackState(
        x=channels_last(select(m, x, _x_cf(track)), 1).contiguous(),
        P=channels_last(select(m, P, _P_cf(track)), 2),
        age_s=track.age_s * (1.0 - m),
        initialised=track.initialised | mask,
    )


def cv_transition(dt: float, dtype: torch.dtype, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    """F [6, 6] and Q [6, 6] per unit sigma_a^2 of the CV model for a step dt.

    F = [[I, dt I], [0, I]]; Q = [[dt^4/4 I, dt^3/2 I], [dt^3/2 I, dt^2 I]]: the acceleration is
    white and constant over the step (discrete white-noise acceleration, Bar-Shalom et al. 2001
    §6.3.2, the same as filterpy's Q_discrete_white_noise(2, dt, block_size=3, order_by_dim=False)).
    """
    eye3 = torch.eye(3, dtype=dtype, device=device)
    zero3 = torch.zeros(3, 3, dtype=dtype, device=device)
    F = torch.cat((torch.cat((eye3, dt * eye3), dim=1), torch.cat((zero3, eye3), dim=1)), dim=0)
    Q = torch.cat(
        (
            torch.cat((dt**4 / 4.0 * eye3, dt**3 / 2.0 * eye3), dim=1),
            torch.cat((dt**3 / 2.0 * eye3, dt**2 * eye3), dim=1),
        ),
        dim=0,
    )
    return F, Q


def inverse_3x3(S: torch.Tensor) -> torch.Tensor:
    """Inverse of [..., 3, 3] matrices by the adjugate (Cramer's rule).

    Written out because batched `torch.linalg` calls on millions of tiny matrices cost far more
    than these few dozen elementwise products on a CPU; S here is always SPD and well
    conditioned (a covariance plus measurement noise).
    """
    return channels_last(_inverse_cf(channels_first(S, 2)), 2)


def information_form(z: torch.Tensor, R: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(R^-1 [B, N, 3, 3], R^-1 z [B, N, 3]) of position measurements z [B, N, 3] with
    covariance R [B, N, 3, 3] (Bar-Shalom et al. 2001, ch. 7): independent measurements of one
    target fuse by adding these."""
    info = _inverse_cf(channels_first(R, 2))
    info_vec = (info * channels_first(z, 1)[None]).sum(1)
    return channels_last(info, 2).contiguous(), channels_last(info_vec, 1).contiguous()


def from_information_form(
    info: torch.Tensor, info_vec: torch.Tensor, valid: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """The measurement (z [B, N, 3], R [B, N, 3, 3]) with information `info`, `info_vec`; rows
    with valid [B, N] False hold z = 0, R = I."""
    m = as_float(valid, info.dtype)
    info = torch.nan_to_num(channels_first(info, 2) * m)
    info.diagonal(dim1=0, dim2=1).add_((1.0 - m).unsqueeze(-1))
    R = _inverse_cf(info)
    z = (R * torch.nan_to_num(channels_first(info_vec, 1) * m)[None]).sum(1)
    return channels_last(z, 1).contiguous(), channels_last(R, 2)


def kf_predict(track: TrackState, dt: float, cfg: TrackerConfig) -> TrackState:
    """x <- F x, P <- F P F^T + sigma_a^2 Q on initialised rows; age += dt on every row.

    With F = [[I, dt I], [0, I]] the product is written blockwise:
    P_pp' = P_pp + dt (P_pv + P_vp) + dt^2 P_vv, P_pv' = P_pv + dt P_vv, P_vp' = P_vp + dt P_vv,
    P_vv' = P_vv, plus sigma_a^2 Q (see `cv_transition`).
    Afterwards each position std is capped at `max_position_std_m` by P <- D P D with
    D = diag(min(1, cap / sigma_i) on position axes, 1 on velocity): a congruence, so P stays
    positive semi-definite and keeps its correlations, and a long-lost track stays bounded.
    Every increment is scaled by the 0/1 `initialised` mask, so the other rows keep their values.
    """
    q = cfg.accel_noise_m_s2**2
    m = as_float(track.initialised, track.x.dtype)
    dt_m = dt * m
    x, P = _x_cf(track), _P_cf(track)
    pp, pv, vp, vv = P[:3, :3], P[:3, 3:], P[3:, :3], P[3:, 3:]
    out = torch.empty((6, 6, *m.shape), dtype=P.dtype, device=P.device)
    torch.addcmul(pv, vv, dt_m, out=out[:3, 3:])
    torch.addcmul(vp, vv, dt_m, out=out[3:, :3])
    torch.addcmul(pp, pv + vp, dt_m, out=out[:3, :3]).addcmul_(vv, dt * dt_m)
    out[3:, 3:] = vv
    _diag_(out[:3, :3], (q * dt**4 / 4.0) * m)
    _diag_(out[:3, 3:], (q * dt**3 / 2.0) * m)
    _diag_(out[3:, :3], (q * dt**3 / 2.0) * m)
    _diag_(out[3:, 3:], (q * dt**2) * m)

    pos_var = out[:3, :3].diagonal(dim1=0, dim2=1).movedim(-1, 0)  # [3, B, N]
    shrink = (cfg.max_position_std_m / pos_var.clamp_min(1e-30).sqrt()).clamp_max_(1.0)
    shrink = select(m, shrink, torch.ones_like(shrink))
    if bool((shrink < 1.0).any()):  # only then (a factor of 1 would change nothing)
        out[:3, :3] *= shrink[:, None] * shrink[None, :]  # d_i d_j, so P stays exactly symmetric
        out[:3, 3:] *= shrink[:, None]
        out[3:, :3] *= shrink[None, :]

    x_new = torch.empty_like(x, memory_format=torch.contiguous_format)
    torch.addcmul(x[:3], x[3:], dt_m, out=x_new[:3])
    x_new[3:] = x[3:]
    return TrackState(
        x=channels_last(x_new, 1).contiguous(),
        P=channels_last(out, 2),
        age_s=track.age_s + dt,
        initialised=track.initialised,
    )


def kf_update_position(track: TrackState, z: torch.Tensor, R: torch.Tensor, valid: torch.Tensor) -> TrackState:
    """Kalman update with a position measurement z [B, N, 3], covariance R [B, N, 3, 3], H = [I 0].

    S = P_pp + R, K = P H^T S^-1 = P[:, :3] S^-1, x += K (z - p), P <- P - K H P = P - K P[:3, :]
    (Bar-Shalom et al. 2001, ch. 5), symmetrised. The optimal-gain form is exact here and, with
    S well conditioned, stays positive definite in float32; rows with valid [B, N] False, or not
    initialised, are unchanged; the age is reset to 0 where the update applies.
    """
    dtype = track.x.dtype
    m = as_float(valid & track.initialised, dtype)
    x, P = _x_cf(track), _P_cf(track)
    # Rows that are not updated get a harmless R = I and a zero innovation, whatever they hold.
    R = torch.nan_to_num(channels_first(R.to(dtype), 2) * m)
    _diag_(R, 1.0 - m)
    innovation = torch.nan_to_num((channels_first(z.to(dtype), 1) - x[:3]) * m)  # [3, B, N]

    PHt = P[:, :3]  # [6, 3, B, N]
    K = _matmul_cf(PHt, _inverse_cf(P[:3, :3] + R))  # [6, 3, B, N]
    x_new = x + (K * innovation).sum(1)
    KHP = _matmul_cf(K, P[:3])  # [6, 6, B, N]
    P_new = torch.addcmul(P, KHP + KHP.transpose(0, 1), -0.5 * m)  # P - sym(K H P) where applied
    return TrackState(
        x=channels_last(x_new, 1).contiguous(),
        P=channels_last(P_new, 2),
        age_s=track.age_s * (1.0 - m),
        initialised=track.initialised,
    )


def fuse_measurements(
    z: torch.Tensor, R: torch.Tensor, valid: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Combine S independent position measurements of one target: z [B, N, S, 3], R [B, N, S, 3, 3].

    Information form (Bar-Shalom et al. 2001, ch. 7): R_comb^-1 = sum_s R_s^-1 and
    z_comb = R_comb sum_s R_s^-1 z_s over the valid [B, N, S] ones. For H = [I 0] one update with
    (z_comb, R_comb) equals S sequential updates, because the information contributions add.
    Returns z_comb [B, N, 3], R_comb [B, N, 3, 3] and any_valid [B, N]; rows with nothing valid
    hold z = 0, R = I.
    """
    dtype, device = z.dtype, z.device
    eye3 = torch.eye(3, dtype=dtype, device=device)
    # Invalid slots may hold anything (even NaN): replace them before any arithmetic.
    R = torch.where(valid[..., None, None], R, eye3)
    z = torch.where(valid[..., None], z, torch.zeros_like(z))
    weight = valid.to(dtype)[..., None, None]  # [B, N, S, 1, 1]
    L = torch.linalg.cholesky(R)
    info = weight * torch.cholesky_inverse(L)  # R_s^-1, [B, N, S, 3, 3]
    info_z = weight[..., 0] * torch.cholesky_solve(z[..., None], L)[..., 0]  # R_s^-1 z_s, [B, N, S, 3]

    any_valid = valid.any(dim=-1)
    info_sum = info.sum(dim=-3) + (~any_valid).to(dtype)[..., None, None] * eye3  # [B, N, 3, 3]
    L_sum = torch.linalg.cholesky(info_sum)
    R_comb = _symmetric(torch.cholesky_inverse(L_sum))
    z_comb = torch.cholesky_solve(info_z.sum(dim=-2)[..., None], L_sum)[..., 0]
    return z_comb, R_comb, any_valid


def kf_update_bearing(
    track: TrackState,
    observer_pos: torch.Tensor,
    bearing: torch.Tensor,
    sigma_rad: torch.Tensor | float,
    valid: torch.Tensor,
) -> TrackState:
    """EKF update with a horizontal world-frame bearing [B, N] = atan2(dy, dx) from observer_pos [B, N, 3].

    h(x) = atan2(p_y - o_y, p_x - o_x), H = [-dy / rho^2, dx / rho^2, 0, 0, 0, 0] (rho the
    horizontal range of the estimate), innovation wrapped into [-pi, pi), optimal-gain covariance
    P - P H^T H P / S (Bar-Shalom et al. 2001, ch. 10). Rows where the estimate lies within 1 m of the observer
    horizontally are skipped (the bearing is undefined there), like invalid or uninitialised ones.
    """
    dtype = track.x.dtype
    x, P = _x_cf(track), _P_cf(track)
    observer = channels_first(observer_pos.to(dtype), 1)
    dx, dy = x[0] - observer[0], x[1] - observer[1]  # [B, N]
    rho2 = dx * dx + dy * dy
    m = as_float(valid & track.initialised, dtype) * gt(rho2, 1.0)
    rho2 = rho2.clamp_min(1.0)
    h_x, h_y = -dy / rho2, dx / rho2  # H = [h_x, h_y, 0, 0, 0, 0]

    sigma = torch.as_tensor(sigma_rad, dtype=dtype, device=x.device)
    predicted = torch.atan2(dy, dx)
    innovation = torch.nan_to_num(wrap_angle(bearing.to(dtype) - predicted) * m)  # [B, N]
    PHt = torch.addcmul(P[:, 0] * h_x, P[:, 1], h_y)  # [6, B, N]
    S = torch.addcmul(h_x * PHt[0], h_y, PHt[1]) + sigma**2  # [B, N]
    x_new = torch.addcmul(x, PHt, innovation / S)
    # P - K S K^T = P - P H^T H P / S: the outer product is symmetric as computed.
    P_new = torch.addcmul(P, PHt[:, None] * PHt[None, :], -m / S)
    return TrackState(
        x=channels_last(x_new, 1).contiguous(),
        P=channels_last(P_new, 2),
        age_s=track.age_s * (1.0 - m),
        initialised=track.initialised,
    )
