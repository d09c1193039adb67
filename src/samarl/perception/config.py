"""Configuration of the perception layer: sonar, tracking filter, ego-motion."""

from __future__ import annotations

from pydantic import Field

from samarl.configbase import StrictModel


class ActiveSonarConfig(StrictModel):
    """Active sonar equation SE = SL - 2 TL + TS - (NL + extra - DI) - DT, P_d = Phi(SE / sigma) (Urick 1983).

    Frequency, sigma_se_db and detection_threshold_db are the least-squares fit of
    `samarl.perception.calibration` to the calm curve of docs/environment.md: Perception (P_d ~ 0.95 at 100 m, 0.5 near
    180 m, ~ 0 beyond 250 m); docs/environment.md gives the table and the reasons.
    """

    frequency_khz: float = Field(
        100.0,
        gt=0.0,
        description="carrier [kHz]; the fit's upper bound: more absorption steepens the tail, and "
        "Thorp's formula is not used beyond ~100 kHz",
    )
    source_level_db: float = Field(180.0, description="SL [dB re 1 uPa @ 1 m], a small AUV-mounted sonar")
    target_strength_db: float = Field(-15.0, description="TS [dB], a vehicle-sized target")
    noise_level_db: float = Field(
        70.0,
        description="NL in the receiver band [dB re 1 uPa]: ~27 dB re uPa^2/Hz at 100 kHz (thermal + "
        "wind) plus self-noise, over a 10 kHz band",
    )
    directivity_index_db: float = Field(
        20.0, description="DI [dB] of one ~20 deg receive beam: 10 log10(4 pi / 0.12 sr)"
    )
    detection_threshold_db: float = Field(12.6, description="DT [dB], fitted (calibration.py)")
    sigma_se_db: float = Field(
        5.57,
        gt=0.0,
        description="spread of SE [dB], P_d = Phi(SE / sigma); fitted, at its lower bound, the 5.57 dB "
        "std of a Rayleigh-fading echo's intensity in dB",
    )
    noise_scale: float = Field(1.0, gt=0.0, description="multiplies every measurement std (2 = interfered)")
    extra_noise_db: float = Field(0.0, ge=0.0, description="added to NL in interfered water")
    sigma_range_m: float = Field(0.5, ge=0.0)
    sigma_range_frac: float = Field(0.01, ge=0.0)
    sigma_bearing_deg: float = Field(1.0, ge=0.0)
    sigma_elevation_deg: float = Field(2.0, ge=0.0)
    max_range_m: float = Field(
        400.0, gt=0.0, description="receiver listening window; beyond it P_d = 0 (well past the fall-off)"
    )
    clutter_rate: float = Field(0.0, ge=0.0, description="expected false detections per ping and observer")


class PassiveSonarConfig(StrictModel):
    enabled: bool = True
    sigma_bearing_deg: float = Field(3.0, ge=0.0)
    max_range_m: float = Field(400.0, gt=0.0)
    detection_probability: float = Field(0.8, ge=0.0, le=1.0)


class TrackerConfig(StrictModel):
    """Constant-velocity Kalman filter (Bar-Shalom, Li & Kirubarajan 2001, §6.3)."""

    accel_noise_m_s2: float = Field(
        0.05,
        gt=0.0,
        description="std sigma_a of the discrete white-noise acceleration, constant over each predict "
        "step (Bar-Shalom et al. 2001, §6.3.2)",
    )
    init_velocity_std_m_s: float = Field(1.0, gt=0.0)
    fresh_age_s: float = Field(10.0, gt=0.0, description="an estimate younger than this is fresh")
    max_position_std_m: float = Field(200.0, gt=0.0, description="covariance is capped here")


class EgoMotionConfig(StrictModel):
    position_std_m: float = Field(1.0, ge=0.0)
    velocity_std_m_s: float = Field(0.02, ge=0.0)


class PerceptionConfig(StrictModel):
    active: ActiveSonarConfig = ActiveSonarConfig()
    passive: PassiveSonarConfig = PassiveSonarConfig()
    tracker: TrackerConfig = TrackerConfig()
    ego: EgoMotionConfig = EgoMotionConfig()
    k_neighbors: int = Field(3, ge=0, le=16, description="teammates in the local observation")
