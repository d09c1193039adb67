"""Active and passive sonar of every AUV, batched over environments, observers and targets.

Shapes: B environments, N observing AUVs, M targets. Every measurement is taken in the world
frame (x east, y north, z up): the bearing is ``atan2(dy, dx)`` of the observer-to-target
vector, counter-clockwise from east, in [-pi, pi); the elevation is ``atan2(dz, horizontal
range)``, positive upwards. Every random draw comes from the generator passed in.

Sources: the active sonar equation and the signal-excess transition zone P_d = Phi(SE / sigma)
are from Urick, *Principles of Underwater Sound* (3rd ed., 1983); the absorption is
Thorp's formula (`samarl.world.acoustics`); the converted-measurement covariance is the
first-order polar-to-Cartesian linearisation of Lerro & Bar-Shalom (1993) and Bar-Shalom,
Li & Kirubarajan (2001).
"""

from __future__ import annotations

import dataclasses
import math

import torch

from samarl.perception.config import ActiveSonarConfig, PassiveSonarConfig
from samarl.tensorstate import TensorState
from samarl.world.acoustics import thorp_db_per_km
from samarl.world.tensorops import as_float, channels_last, channels_first, le, lt, select, wrap_angle

# Added to every converted covariance [m^2]: the first-order covariance loses rank when the
# measured elevation is +-90 deg (bearing no longer moves the point), and a 1 cm floor keeps it
# positive definite for Cholesky in float32 while staying far below every real std (>= 0.5 m).
_COV_FLOOR_M2 = 1e-4


def transmission_loss_db(range_m: torch.Tensor, frequency_khz: float) -> torch.Tensor:
    """One-way TL = 20 log10(r) + alpha(f) r / 1000 [dB]: spherical spreading plus Thorp absorption.

    Urick (1983); TL is referred to 1 m, so ranges below 1 m are taken as 1 m.
    """
    r = range_m.clamp_min(1.0)
    alpha_db_per_m = thorp_db_per_km(frequency_khz) / 1000.0
    return torch.log10(r).mul_(20.0).add_(r, alpha=alpha_db_per_m)


def _signal_excess_offset_db(cfg: ActiveSonarConfig) -> float:
    """SL + TS - (NL + extra - DI) - DT: the part of the signal excess that does not depend on range."""
    noise_db = cfg.noise_level_db + cfg.extra_noise_db - cfg.directivity_index_db
    return cfg.source_level_db + cfg.target_strength_db - noise_db - cfg.detection_threshold_db


def signal_excess_db(range_m: torch.Tensor, cfg: ActiveSonarConfig) -> torch.Tensor:
    """Active sonar equation, noise-limited: SE = SL - 2 TL + TS - (NL + extra - DI) - DT (Urick 1983)."""
    return transmission_loss_db(range_m, cfg.frequency_khz).mul_(-2.0).add_(_signal_excess_offset_db(cfg))


def detection_probability(range_m: torch.Tensor, cfg: ActiveSonarConfig) -> torch.Tensor:
    """P_d = Phi(SE / sigma_SE) inside the receiver window, 0 beyond `max_range_m` (Urick 1983).

    SE fluctuates from ping to ping with a Gaussian spread sigma_SE in dB, so a target is detected
    with probability Phi(SE / sigma_SE); P_d = 0.5 where SE = 0.
    """
    se = transmission_loss_db(range_m, cfg.frequency_khz)
    pd = torch.special.ndtr(se.mul_(-2.0 / cfg.sigma_se_db).add_(_signal_excess_offset_db(cfg) / cfg.sigma_se_db))
    return pd.mul_(le(range_m, cfg.max_range_m))


def _polar_to_cartesian_cf(range_m: torch.Tensor, bearing: torch.Tensor, elevation: torch.Tensor) -> torch.Tensor:
    """(r, bearing, elevation) [...] -> relative position [3, ...], channel-first."""
    r_h = range_m * torch.cos(elevation)
    return torch.stack((r_h * torch.cos(bearing), r_h * torch.sin(bearing), range_m * torch.sin(elevation)))


def polar_to_cartesian(range_m: torch.Tensor, bearing: torch.Tensor, elevation: torch.Tensor) -> torch.Tensor:
    """(r, bearing, elevation) [...] -> relative position [..., 3] in the world frame."""
    return channels_last(_polar_to_cartesian_cf(range_m, bearing, elevation), 1)


def _converted_covariance_cf(
    range_m: torch.Tensor,
    bearing: torch.Tensor,
    elevation: torch.Tensor,
    sigma_range_m: torch.Tensor,
    sigma_bearing_rad: float,
    sigma_elevation_rad: float,
) -> torch.Tensor:
    """`converted_covariance`, channel-first: [3, 3, ...]."""
    cos_b, sin_b = torch.cos(bearing), torch.sin(bearing)
    cos_e, sin_e = torch.cos(elevation), torch.sin(elevation)
    zero = torch.zeros_like(range_m)
    # Rows: the unit directions of d/dr, d/db / r, d/de / r; their weights s_r^2, (r s_b)^2, (r s_e)^2.
    axes = torch.stack(
        (
            torch.stack((cos_e * cos_b, cos_e * sin_b, sin_e)),
            torch.stack((-cos_e * sin_b, cos_e * cos_b, zero)),
            torch.stack((-sin_e * cos_b, -sin_e * sin_b, cos_e)),
        )
    )  # [3 (column of J), 3 (x, y, z), ...]
    r2 = range_m * range_m
    weight = torch.stack((sigma_range_m * sigma_range_m, sigma_bearing_rad**2 * r2, sigma_elevation_rad**2 * r2))
    weighted = axes * weight[:, None]
    cov = axes[0, :, None] * weighted[0, None, :]
    cov.addcmul_(axes[1, :, None], weighted[1, None, :]).addcmul_(axes[2, :, None], weighted[2, None, :])
    cov.diagonal(dim1=0, dim2=1).add_(_COV_FLOOR_M2)
    return cov


def converted_covariance(
    range_m: torch.Tensor,
    bearing: torch.Tensor,
    elevation: torch.Tensor,
    sigma_range_m: torch.Tensor,
    sigma_bearing_rad: float,
    sigma_elevation_rad: float,
) -> torch.Tensor:
    """Covariance [..., 3, 3] of the Cartesian point converted from noisy (r, b, e), to first order.

    R = J diag(s_r^2, s_b^2, s_e^2) J^T with J = d(x, y, z) / d(r, b, e) evaluated at the measured
    values (Lerro & Bar-Shalom 1993, the "linearised" converted measurement). The columns of J are
    orthogonal, so R is a sum of three rank-one terms along range, cross-range and vertical.
    """
    return channels_last(
        _converted_covariance_cf(range_m, bearing, elevation, sigma_range_m, sigma_bearing_rad, sigma_elevation_rad), 2
    )


@dataclasses.dataclass
class SonarGeometry:
    """True relative geometry of every observer [B, N] and target [B, M]: rel [3, B, N, M]
    (channel-first), range, horizontal range, bearing, elevation [B, N, M]. Active and passive
    sonar share it when they listen to the same pairs."""

    rel: torch.Tensor
    range_m: torch.Tensor
    horizontal_m: torch.Tensor
    bearing: torch.Tensor
    elevation: torch.Tensor


def sonar_geometry(observer_pos: torch.Tensor, target_pos: torch.Tensor) -> SonarGeometry:
    """The geometry of observers [B, N, 3] and targets [B, M, 3]."""
    b, n, m = observer_pos.shape[0], observer_pos.shape[1], target_pos.shape[1]
    rel = torch.empty(3, b, n, m, dtype=observer_pos.dtype, device=observer_pos.device)
    torch.sub(channels_first(target_pos, 1)[:, :, None, :], channels_first(observer_pos, 1)[:, :, :, None], out=rel)
    horizontal = torch.hypot(rel[0], rel[1])
    return SonarGeometry(
        rel=rel,
        range_m=torch.hypot(horizontal, rel[2]),
        horizontal_m=horizontal,
        bearing=torch.atan2(rel[1], rel[0]),
        elevation=torch.atan2(rel[2], horizontal),
    )


def _able_to_see(
    shape: torch.Size,
    alive: torch.Tensor | None,
    blocked: torch.Tensor | None,
    dtype: torch.dtype,
    device: torch.device,
) -> torch.Tensor:
    """[B, N, M] 0/1: the observer is alive and its line of sight to the target is clear."""
    ok = torch.ones(shape, dtype=dtype, device=device)
    if alive is not None:
        ok = ok * as_float(alive, dtype)[:, :, None]
    if blocked is not None:
        ok = ok * (1.0 - as_float(blocked, dtype))
    return ok


@dataclasses.dataclass
class ActiveDetections(TensorState):
    """One ping of every AUV's active sonar. Slots that are not detected hold zeros (and an
    identity `rel_cov`), so nothing about an undetected target leaks into observations.

    `is_clutter` marks false detections; it is ground truth for tests and metrics, not something
    an AUV knows.
    """

    detected: torch.Tensor  # [B, N, M] bool
    range_m: torch.Tensor  # [B, N, M] measured range
    bearing: torch.Tensor  # [B, N, M] measured world-frame bearing [rad], atan2(dy, dx)
    elevation: torch.Tensor  # [B, N, M] measured elevation [rad], atan2(dz, horizontal range)
    rel_pos: torch.Tensor  # [B, N, M, 3] measured target position relative to the observer
    rel_cov: torch.Tensor  # [B, N, M, 3, 3] converted-measurement covariance of rel_pos
    is_clutter: torch.Tensor  # [B, N, M] bool


@dataclasses.dataclass
class PassiveDetections(TensorState):
    detected: torch.Tensor  # [B, N, M] bool
    bearing: torch.Tensor  # [B, N, M] measured world-frame bearing [rad]; 0 where not detected


def active_sonar(
    observer_pos: torch.Tensor,
    target_pos: torch.Tensor,
    cfg: ActiveSonarConfig,
    generator: torch.Generator,
    alive: torch.Tensor | None = None,
    blocked: torch.Tensor | None = None,
    geometry: SonarGeometry | None = None,
) -> ActiveDetections:
    """One ping of every observer [B, N, 3] at every target [B, M, 3].

    A target is detected with P_d(true range) if the observer is alive ([B, N]) and the path is
    not `blocked` ([B, N, M]). A detection measures range, bearing and elevation with independent
    Gaussian noise, std sigma_r = (sigma_range_m + sigma_range_frac r) noise_scale, sigma_bearing
    and sigma_elevation times noise_scale.

    Clutter (a simplification that keeps the tensors fixed-size): the ping's `clutter_rate`
    false detections are spread over the M target slots, Poisson(clutter_rate / M) each, so a
    slot holds at least one with probability 1 - exp(-clutter_rate / M). A false detection is
    reported only in a slot whose target was missed (one report per slot, the true echo wins),
    including a blocked one, and is drawn uniformly over the measurement space: range in
    [0, max_range_m], bearing in [-pi, pi), elevation in [-pi/2, pi/2] (Bar-Shalom et al. 2001,
    uniform clutter). Dead observers report nothing. `geometry`: the pairs' `sonar_geometry`, if
    already computed.
    """
    geo = geometry if geometry is not None else sonar_geometry(observer_pos, target_pos)
    true_range = geo.range_m
    shape, dtype, device = true_range.shape, true_range.dtype, true_range.device

    def normal() -> torch.Tensor:
        return torch.randn(shape, generator=generator, dtype=dtype, device=device)

    def uniform() -> torch.Tensor:
        return torch.rand(shape, generator=generator, dtype=dtype, device=device)

    can_see = _able_to_see(shape, alive, None, dtype, device)  # alive; the path is checked below
    hit = can_see * lt(uniform(), detection_probability(true_range, cfg))
    if blocked is not None:
        hit = hit * (1.0 - as_float(blocked, dtype))

    sigma_bearing = math.radians(cfg.sigma_bearing_deg) * cfg.noise_scale
    sigma_elevation = math.radians(cfg.sigma_elevation_deg) * cfg.noise_scale
    sigma_range = (true_range * cfg.sigma_range_frac).add_(cfg.sigma_range_m).mul_(cfg.noise_scale)
    # abs: a range is never negative (matters only within a few sigma of the observer).
    range_m = torch.addcmul(true_range, sigma_range, normal()).abs_()
    bearing = wrap_angle(torch.add(geo.bearing, normal(), alpha=sigma_bearing))
    # Not clamped to +-pi/2: the conversion to Cartesian stays exact past the pole.
    elevation = torch.add(geo.elevation, normal(), alpha=sigma_elevation)

    is_clutter = torch.zeros(shape, dtype=dtype, device=device)
    if cfg.clutter_rate > 0.0:
        n_slots = shape[-1]
        p_false = 1.0 - math.exp(-cfg.clutter_rate / n_slots)
        is_clutter = can_see * (1.0 - hit) * lt(uniform(), p_false)  # blocked slots included
        range_m = select(is_clutter, cfg.max_range_m * uniform(), range_m)
        bearing = select(is_clutter, math.pi * (2.0 * uniform() - 1.0), bearing)
        elevation = select(is_clutter, 0.5 * math.pi * (2.0 * uniform() - 1.0), elevation)
    detected = hit + is_clutter  # 0/1: a clutter report only fills a missed slot

    # The receiver only knows what it measured: the covariance uses the measured range in sigma_r.
    sigma_range_measured = (range_m * cfg.sigma_range_frac).add_(cfg.sigma_range_m).mul_(cfg.noise_scale)
    rel_pos = _polar_to_cartesian_cf(range_m, bearing, elevation) * detected
    rel_cov = _converted_covariance_cf(
        range_m, bearing, elevation, sigma_range_measured, sigma_bearing, sigma_elevation
    )
    eye = torch.eye(3, dtype=dtype, device=device).view(3, 3, *([1] * len(shape)))
    return ActiveDetections(
        detected=detected > 0,
        range_m=range_m * detected,
        bearing=bearing * detected,
        elevation=elevation * detected,
        rel_pos=channels_last(rel_pos, 1),
        rel_cov=channels_last(select(detected, rel_cov, eye), 2),
        is_clutter=is_clutter > 0,
    )


def passive_sonar(
    observer_pos: torch.Tensor,
    target_pos: torch.Tensor,
    cfg: PassiveSonarConfig,
    generator: torch.Generator,
    alive: torch.Tensor | None = None,
    blocked: torch.Tensor | None = None,
    geometry: SonarGeometry | None = None,
) -> PassiveDetections:
    """Bearing-only listening of every observer [B, N, 3] to every target [B, M, 3].

    A target radiates continuously, so detection is a fixed probability `detection_probability`
    per step inside `max_range_m` (no transition-zone model: the targets' source levels are not
    known); the world-frame bearing carries Gaussian noise of std `sigma_bearing_deg`.
    """
    geo = geometry if geometry is not None else sonar_geometry(observer_pos, target_pos)
    shape, dtype, device = geo.range_m.shape, geo.range_m.dtype, geo.range_m.device
    draw = torch.rand(shape, generator=generator, dtype=dtype, device=device)
    noise = torch.randn(shape, generator=generator, dtype=dtype, device=device)
    if not cfg.enabled:
        return PassiveDetections(
            detected=torch.zeros(shape, dtype=torch.bool, device=device),
            bearing=torch.zeros(shape, dtype=dtype, device=device),
        )
    detected = (
        _able_to_see(shape, alive, blocked, dtype, device)
        * le(geo.range_m, cfg.max_range_m)
        * lt(draw, cfg.detection_probability)
    )
    bearing = wrap_angle(torch.add(geo.bearing, noise, alpha=math.radians(cfg.sigma_bearing_deg)))
    return PassiveDetections(detected=detected > 0, bearing=bearing * detected)
