"""Configuration of the physical world: arena, terrain, obstacles, AUVs, targets, currents."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from samarl.configbase import StrictModel


class ArenaConfig(StrictModel):
    size_m: float = Field(600.0, gt=50.0, description="side of the square arena [m]")
    depth_min_m: float = Field(120.0, gt=10.0, description="shallowest seafloor depth [m]")
    depth_max_m: float = Field(160.0, gt=10.0, description="deepest seafloor depth [m]")
    terrain_cells: int = Field(33, ge=3, le=257, description="height-map grid points per side")
    terrain_smoothness: float = Field(
        3.0, gt=0.0, description="spectral decay exponent of the random height map (higher = smoother)"
    )

    @model_validator(mode="after")
    def _depth_order(self) -> "ArenaConfig":
        if self.depth_max_m < self.depth_min_m:
            raise ValueError(
                f"depth_max_m={self.depth_max_m} is shallower than depth_min_m={self.depth_min_m}; "
                "need depth_min_m <= depth_max_m"
            )
        return self


class ObstacleConfig(StrictModel):
    count_min: int = Field(3, ge=0, le=64)
    count_max: int = Field(8, ge=0, le=64)
    radius_min_m: float = Field(15.0, gt=0.0)
    radius_max_m: float = Field(40.0, gt=0.0)
    kinds: tuple[Literal["sphere", "cylinder"], ...] = ("sphere", "cylinder")
    clearance_m: float = Field(
        40.0, ge=0.0, description="keep-out distance between obstacles and the AUV launch area / targets"
    )
    top_depth_m: tuple[float, float] = Field(
        (10.0, 80.0),
        description="depth range of sphere centres and cylinder tops, so obstacles reach the working depths",
    )

    @model_validator(mode="after")
    def _ranges(self) -> "ObstacleConfig":
        lo, hi = self.top_depth_m
        if not 0.0 <= lo <= hi:
            raise ValueError(f"top_depth_m={self.top_depth_m} must satisfy 0 <= shallow <= deep")
        if self.count_max < self.count_min:
            raise ValueError(f"count_max={self.count_max} < count_min={self.count_min}")
        if self.radius_max_m < self.radius_min_m:
            raise ValueError(f"radius_max_m={self.radius_max_m} < radius_min_m={self.radius_min_m}")
        if not self.kinds:
            raise ValueError("kinds must name at least one of 'sphere', 'cylinder'")
        return self


class AUVConfig(StrictModel):
    """REMUS-100-class vehicle (Prestero 2001; Fossen 2011). Defaults: docs/environment.md, "AUV dynamics"."""

    dynamics: Literal["auv", "particle"] = "auv"
    length_m: float = Field(1.6, gt=0.0)
    diameter_m: float = Field(0.19, gt=0.0)
    mass_kg: float = Field(37.0, gt=0.0)
    added_mass_surge_kg: float = Field(0.93, ge=0.0, description="-X_udot (Prestero 2001)")
    drag_coefficient: float = Field(0.42, gt=0.0, description="C_d of D = 1/2 rho C_d A u^2")
    water_density_kg_m3: float = Field(1025.0, gt=0.0)
    max_thrust_n: float = Field(40.0, gt=0.0, description="sets top speed ~2.5 m/s")
    max_speed_m_s: float = Field(2.5, gt=0.0)
    cruise_speed_m_s: float = Field(1.5, gt=0.0)
    max_yaw_rate_deg_s: float = Field(10.0, gt=0.0)
    max_pitch_deg: float = Field(30.0, gt=0.0, lt=90.0)
    max_pitch_rate_deg_s: float = Field(10.0, gt=0.0)
    yaw_inertia_kg_m2: float = Field(8.3, gt=0.0, description="I_zz - N_rdot (Prestero 2001)")
    pitch_inertia_kg_m2: float = Field(8.3, gt=0.0, description="I_yy - M_qdot (Prestero 2001)")
    yaw_damping_n_m_s: float = Field(9.4, ge=0.0, description="-N_r, linear yaw damping")
    pitch_damping_n_m_s: float = Field(9.4, ge=0.0, description="-M_q, linear pitch damping")
    metacentric_bg_m: float = Field(0.0196, ge=0.0, description="z_G - z_B, pitch restoring arm")
    max_yaw_torque_n_m: float = Field(4.0, gt=0.0)
    max_pitch_torque_n_m: float = Field(8.0, gt=0.0)
    max_accel_m_s2: float = Field(1.0, gt=0.0, description="particle mode limit; also a_max of r_smooth")
    collision_radius_m: float = Field(1.0, gt=0.0, description="AUV hull as a sphere for collisions")

    @model_validator(mode="after")
    def _speeds(self) -> "AUVConfig":
        if self.cruise_speed_m_s > self.max_speed_m_s:
            raise ValueError(f"cruise_speed_m_s={self.cruise_speed_m_s} exceeds max_speed_m_s={self.max_speed_m_s}")
        return self


class TargetConfig(StrictModel):
    motion: Literal["random_turn", "evasive", "waypoint", "mixed"] = "random_turn"
    speed_min_m_s: float = Field(0.4, ge=0.0)
    speed_max_m_s: float = Field(1.2, ge=0.0)
    turn_interval_min_s: float = Field(30.0, gt=0.0)
    turn_interval_max_s: float = Field(120.0, gt=0.0)
    max_turn_rate_deg_s: float = Field(6.0, gt=0.0)
    depth_band_m: tuple[float, float] = (20.0, 90.0)
    evasive_trigger_m: float = Field(50.0, gt=0.0)
    evasive_speed_gain: float = Field(1.6, ge=1.0)
    evasive_speed_max_m_s: float = Field(
        2.0, gt=0.0, description="cap of the evasive speed; must stay below the AUVs' max speed"
    )
    evasive_duration_s: float = Field(20.0, gt=0.0)
    evasive_cooldown_s: float = Field(40.0, ge=0.0)
    waypoint_count: int = Field(4, ge=1, le=32)
    wall_margin_m: float = Field(40.0, ge=0.0)
    obstacle_margin_m: float = Field(25.0, ge=0.0)
    collision_radius_m: float = Field(1.5, gt=0.0)

    @model_validator(mode="after")
    def _ranges(self) -> "TargetConfig":
        if self.speed_max_m_s < self.speed_min_m_s:
            raise ValueError(f"speed_max_m_s={self.speed_max_m_s} < speed_min_m_s={self.speed_min_m_s}")
        if self.turn_interval_max_s < self.turn_interval_min_s:
            raise ValueError("turn_interval_max_s < turn_interval_min_s")
        lo, hi = self.depth_band_m
        if not 0.0 <= lo <= hi:
            raise ValueError(f"depth_band_m={self.depth_band_m} must satisfy 0 <= shallow <= deep")
        return self


class CurrentConfig(StrictModel):
    """Gauss-Markov background + Lamb-Oseen vortices + shear (Fossen 2011 §8.3; Lamb 1932)."""

    max_speed_m_s: float = Field(0.1, ge=0.0, description="V_max clamp of the background current")
    mean_speed_m_s: float = Field(0.05, ge=0.0)
    time_constant_s: float = Field(300.0, gt=0.0, description="1/mu of V' + mu V = w")
    speed_noise_m_s: float = Field(0.01, ge=0.0, description="std of w over one time constant")
    direction_noise_deg_s: float = Field(0.2, ge=0.0, description="random walk of the direction")
    vortex_count: int = Field(0, ge=0, le=32)
    vortex_peak_speed_m_s: float = Field(0.6, ge=0.0)
    vortex_core_radius_m: float = Field(60.0, gt=0.0)
    vortex_drift_m_s: float = Field(0.05, ge=0.0)
    shear_per_100m: float = Field(0.3, ge=0.0, description="fractional speed loss per 100 m of depth")
    gust_speed_m_s: float = Field(0.0, ge=0.0, description="std of short gusts added to the background")
    gust_time_constant_s: float = Field(10.0, gt=0.0)

    @model_validator(mode="after")
    def _mean(self) -> "CurrentConfig":
        if self.mean_speed_m_s > self.max_speed_m_s:
            raise ValueError(f"mean_speed_m_s={self.mean_speed_m_s} exceeds max_speed_m_s={self.max_speed_m_s}")
        return self


class WorldConfig(StrictModel):
    arena: ArenaConfig = ArenaConfig()
    obstacles: ObstacleConfig = ObstacleConfig()
    auv: AUVConfig = AUVConfig()
    targets: TargetConfig = TargetConfig()
    currents: CurrentConfig = CurrentConfig()

    @model_validator(mode="after")
    def _fits(self) -> "WorldConfig":
        if 2.0 * self.obstacles.radius_max_m >= self.arena.size_m:
            raise ValueError(
                f"arena.size_m={self.arena.size_m} is too small for obstacles of radius up to "
                f"{self.obstacles.radius_max_m} m (need size_m > 2*radius_max_m)"
            )
        if self.targets.depth_band_m[1] >= self.arena.depth_min_m:
            raise ValueError(
                f"targets.depth_band_m deep end {self.targets.depth_band_m[1]} m reaches the seafloor "
                f"(arena.depth_min_m={self.arena.depth_min_m})"
            )
        if self.targets.speed_max_m_s >= self.auv.max_speed_m_s:
            raise ValueError(
                f"targets.speed_max_m_s={self.targets.speed_max_m_s} must stay below "
                f"auv.max_speed_m_s={self.auv.max_speed_m_s}: targets are slower than the AUVs"
            )
        if self.targets.evasive_speed_max_m_s >= self.auv.max_speed_m_s:
            raise ValueError(
                f"targets.evasive_speed_max_m_s={self.targets.evasive_speed_max_m_s} must stay below "
                f"auv.max_speed_m_s={self.auv.max_speed_m_s}: even evading, targets are slower than the AUVs"
            )
        return self
