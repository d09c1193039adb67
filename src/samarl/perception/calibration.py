"""Least-squares calibration of the active sonar defaults to the detection curve of docs/environment.md: Perception.

The target: in calm water P_d ~ 0.95 at 100 m, ~ 0.5 at 180 m and ~ 0 past 250 m. Source level,
target strength, noise level and directivity index are fixed by the hardware and the sea
(`ActiveSonarConfig`); the fit chooses the frequency, the spread sigma_SE and the detection
threshold DT, minimising the squared P_d residuals at `CALIBRATION_POINTS`.

Why the three points cannot all be met: with SE(180 m) = 0, P_d(100) = 0.95 together with
P_d(250) <= 0.05 needs |SE(250)| >= SE(100), but two-way spreading and absorption give
SE(100) = 10.2 dB + 0.16 alpha and |SE(250)| = 5.7 dB + 0.14 alpha (alpha in dB/km), a ratio
below 0.875 for any absorption. So the fit trades a P_d(100) above 0.95 for a tail that is
small at 250 m: it drives sigma_SE to its lower bound and the frequency to its upper bound (both
steepen the fall-off) and places DT so the curve passes near 0.5 at 180 m. The bounds are physical:

- sigma_SE >= 5.57 dB: a target echo made of many scatterers has Rayleigh amplitude, so its
  intensity is exponential and 10 log10 of it has std 10/ln(10) * pi/sqrt(6) = 5.57 dB; a
  smaller SE spread would ignore that fading.
- frequency <= 100 kHz: Thorp's formula is a low-frequency fit whose MgSO4 relaxation term sits
  at sqrt(4100) ~ 64 kHz; it is not used much beyond that.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import torch
from scipy.optimize import least_squares

from samarl.perception.config import ActiveSonarConfig
from samarl.perception.sonar import detection_probability

CALIBRATION_POINTS: tuple[tuple[float, float], ...] = ((100.0, 0.95), (180.0, 0.5), (250.0, 0.0))
RAYLEIGH_SE_STD_DB = 10.0 / math.log(10.0) * math.pi / math.sqrt(6.0)
FREQUENCY_BOUNDS_KHZ = (20.0, 100.0)
SIGMA_SE_BOUNDS_DB = (RAYLEIGH_SE_STD_DB, 15.0)
DETECTION_THRESHOLD_BOUNDS_DB = (-20.0, 40.0)


@dataclasses.dataclass(frozen=True)
class SonarFit:
    frequency_khz: float
    sigma_se_db: float
    detection_threshold_db: float
    ranges_m: tuple[float, ...]
    target_pd: tuple[float, ...]
    fitted_pd: tuple[float, ...]

    def config(self, base: ActiveSonarConfig) -> ActiveSonarConfig:
        """`base` with the three fitted values put in."""
        return base.model_copy(
            update={
                "frequency_khz": self.frequency_khz,
                "sigma_se_db": self.sigma_se_db,
                "detection_threshold_db": self.detection_threshold_db,
            }
        )


def fit_active_sonar(
    base: ActiveSonarConfig | None = None,
    points: tuple[tuple[float, float], ...] = CALIBRATION_POINTS,
) -> SonarFit:
    """Fit (frequency, sigma_SE, DT) of `base` (default: the calm defaults) to `points` (range, P_d)."""
    base = base or ActiveSonarConfig()
    ranges = torch.tensor([r for r, _ in points], dtype=torch.float64)
    targets = np.array([p for _, p in points])

    def pd_at(params: np.ndarray) -> np.ndarray:
        frequency, sigma, threshold = (float(v) for v in params)
        cfg = base.model_copy(
            update={"frequency_khz": frequency, "sigma_se_db": sigma, "detection_threshold_db": threshold}
        )
        return detection_probability(ranges, cfg).numpy()

    lower = (FREQUENCY_BOUNDS_KHZ[0], SIGMA_SE_BOUNDS_DB[0], DETECTION_THRESHOLD_BOUNDS_DB[0])
    upper = (FREQUENCY_BOUNDS_KHZ[1], SIGMA_SE_BOUNDS_DB[1], DETECTION_THRESHOLD_BOUNDS_DB[1])
    start = np.array([50.0, 8.0, 10.0])
    # diff_step 1e-3: Thorp's absorption is computed in float32, finer finite differences are noise.
    result = least_squares(
        lambda p: pd_at(p) - targets, start, bounds=(lower, upper), x_scale=(10.0, 1.0, 1.0), diff_step=1e-3
    )
    frequency, sigma, threshold = (float(v) for v in result.x)
    return SonarFit(
        frequency_khz=frequency,
        sigma_se_db=sigma,
        detection_threshold_db=threshold,
        ranges_m=tuple(float(r) for r in ranges),
        target_pd=tuple(float(p) for p in targets),
        fitted_pd=tuple(float(p) for p in pd_at(result.x)),
    )
