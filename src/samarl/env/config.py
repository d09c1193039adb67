"""The scenario configuration: every layer's settings, the presets shipped as files, overrides.

A scenario is the defaults of every model below, then a *scale* preset file (``4v2.toml``:
team sizes and arena), then a *condition* preset file (``calm.toml`` or ``interfered.toml``),
then the user's overrides. The result is validated once, here; a mistake names the field, the
value and what is allowed.
"""

from __future__ import annotations

import collections.abc
import copy
import json
import tomllib
import typing
from importlib import resources
from typing import Any, Literal, Mapping

from pydantic import Field, ValidationError, model_validator

from samarl.comms.config import NetworkConfig
from samarl.configbase import StrictModel
from samarl.execution.config import ExecutionConfig
from samarl.perception.config import PerceptionConfig
from samarl.world.config import WorldConfig

SCALES = ("4v2", "6v3", "12v4", "24v8", "48v16")
CONDITIONS = ("calm", "interfered")
PAPER_SCALES = ("4v2", "6v3", "12v4")


class ConfigError(ValueError):
    """A configuration that cannot be loaded: the message names the field, value and allowed values."""


class RewardConfig(StrictModel):
    """Multi-objective reward of docs/environment.md: Reward."""

    d_target_m: float = Field(30.0, gt=0.0, description="desired tracking range")
    d_auv_m: float = Field(10.0, gt=0.0, description="minimum safe spacing between AUVs")
    w_track: float = Field(1.0, ge=0.0)
    w_form: float = Field(0.3, ge=0.0)
    w_smooth: float = Field(0.1, ge=0.0)
    w_vel: float = Field(0.3, ge=0.0)
    w_safety: float = Field(5.0, ge=0.0)
    spacing_penalty: float = Field(1.0, ge=0.0, description="r_form penalty per teammate closer than d_auv")
    # Potential-based shaping of the tracking term (Ng, Harada & Russell 1999), part of the scene
    # reward: F = gamma_a * Phi(s') - Phi(s), Phi = -|d - d_target| / approach_scale_m. It pays
    # for closing the distance from far away, where r_track is nearly flat, and leaves the optimal
    # policy of a learner that discounts with approach_gamma unchanged. docs/learning.md measures it.
    coordination_range_m: float | None = Field(
        None,
        gt=0.0,
        description="r_vel and r_form count only within this distance of the AUV's target (None: everywhere)",
    )
    w_approach: float = Field(1.0, ge=0.0, description="weight of the approach shaping (0: off)")
    approach_to: Literal["ring", "slot"] = Field(
        "ring",
        description="Phi's distance: to the ring around the target (|d - d_target|) or to the AUV's ring slot point",
    )
    approach_scale_m: float = Field(10.0, gt=0.0, description="metres of |d - d_target| per unit of potential")
    approach_gamma: float = Field(0.99, gt=0.0, le=1.0, description="discount of the shaping; the learner's gamma")

    @model_validator(mode="after")
    def _spacing(self) -> "RewardConfig":
        if self.d_auv_m >= 2.0 * self.d_target_m:
            raise ValueError(
                f"d_auv_m={self.d_auv_m} must be below the ring diameter 2*d_target_m={2 * self.d_target_m}"
            )
        return self


class EpisodeConfig(StrictModel):
    n_auvs: int = Field(4, ge=1, le=256)
    n_targets: int = Field(2, ge=1, le=128)
    dt_s: float = Field(1.0, gt=0.0, description="policy step, the Control_cycle")
    max_steps: int = Field(400, ge=1)
    launch_spread_m: float = Field(30.0, ge=0.0, description="AUVs start dispersed within this radius")
    launch_depth_m: float = Field(40.0, ge=0.0)
    target_distance_m: tuple[float, float] = (100.0, 300.0)
    coarse_position_std_m: float = Field(50.0, ge=0.0, description="USV's Glo_Request target hint")
    terminate_on_collision: bool = False
    scene_obstacle_range_m: float = Field(25.0, gt=0.0, description="scene 3 trigger (docs/environment.md: Scenes)")
    failed_auvs: list[int] = Field(
        default_factory=list, description="AUVs switched off (a fault) after fail_at_step steps of every episode"
    )
    failed_heads: int = Field(
        0,
        ge=0,
        description="LC-AUVs switched off after fail_at_step steps: the heads of that moment, lowest index first",
    )
    failed_followers: int = Field(
        0,
        ge=0,
        description="followers switched off after fail_at_step steps, drawn at random among those of that moment",
    )
    fail_at_step: int = Field(
        0, ge=0, description="steps after which the failed AUVs switch off (0: before the first action)"
    )
    fault_share: float = Field(
        1.0,
        ge=0.0,
        le=1.0,
        description="share of episodes in which the faults above happen, drawn per world at the fault step "
        "(1: every episode; below 1, training sees teams with and without the fault)",
    )

    @property
    def has_faults(self) -> bool:
        """Whether the episode schedules a fault (`failed_auvs`, `failed_heads`, `failed_followers`)."""
        return bool(self.failed_auvs or self.failed_heads or self.failed_followers)

    def without_faults(self) -> "EpisodeConfig":
        """This episode with no scheduled fault (and the fault settings at their defaults)."""
        clear = {"failed_auvs": [], "failed_heads": 0, "failed_followers": 0, "fail_at_step": 0, "fault_share": 1.0}
        return self.model_copy(update=clear)

    @model_validator(mode="after")
    def _teams(self) -> "EpisodeConfig":
        if self.n_targets > self.n_auvs:
            raise ValueError(f"n_targets={self.n_targets} exceeds n_auvs={self.n_auvs}: every target needs an AUV")
        lo, hi = self.target_distance_m
        if not 0.0 <= lo <= hi:
            raise ValueError(f"target_distance_m={self.target_distance_m} must satisfy 0 <= near <= far")
        bad = [i for i in self.failed_auvs if not 0 <= i < self.n_auvs]
        if bad or len(set(self.failed_auvs)) != len(self.failed_auvs):
            raise ValueError(f"failed_auvs={self.failed_auvs}: need distinct AUV indices in 0..{self.n_auvs - 1}")
        failing = len(self.failed_auvs) + self.failed_heads + self.failed_followers
        if failing > self.n_auvs:
            raise ValueError(
                f"failed_auvs ({len(self.failed_auvs)}), failed_heads ({self.failed_heads}) and failed_followers "
                f"({self.failed_followers}) switch off {failing} AUVs; the team has n_auvs={self.n_auvs}"
            )
        if self.fail_at_step >= self.max_steps and failing:
            raise ValueError(f"fail_at_step={self.fail_at_step} is not inside an episode of max_steps={self.max_steps}")
        return self


class ScenarioConfig(StrictModel):
    name: str = "custom"
    world: WorldConfig = WorldConfig()
    perception: PerceptionConfig = PerceptionConfig()
    execution: ExecutionConfig = ExecutionConfig()
    network: NetworkConfig = NetworkConfig()
    reward: RewardConfig = RewardConfig()
    episode: EpisodeConfig = EpisodeConfig()

    @model_validator(mode="after")
    def _consistent(self) -> "ScenarioConfig":
        half = self.world.arena.size_m / 2.0
        if self.episode.target_distance_m[1] + self.episode.launch_spread_m > 1.5 * half * 2**0.5:
            raise ValueError(
                f"episode.target_distance_m up to {self.episode.target_distance_m[1]} m does not fit an "
                f"arena of world.arena.size_m={self.world.arena.size_m}"
            )
        if self.reward.d_target_m * 2 >= self.world.arena.size_m:
            raise ValueError("reward.d_target_m is larger than half the arena")
        if self.episode.launch_depth_m >= self.world.arena.depth_min_m:
            raise ValueError(
                f"episode.launch_depth_m={self.episode.launch_depth_m} is below the seafloor "
                f"(world.arena.depth_min_m={self.world.arena.depth_min_m})"
            )
        if self.network.kind == "acoustic":
            from samarl.comms.bands import band_schedules

            # A beacon cycle that does not fit is a configuration error (ScheduleError: the numbers).
            band_schedules(
                self.network,
                self.episode.n_auvs,
                self.episode.n_targets,
                self.world.arena.size_m,
                self.world.arena.depth_max_m,
                self.episode.dt_s,
            )
        return self

    @property
    def n_clusters(self) -> int:
        n, k = self.episode.n_auvs, self.network.max_cluster_size
        return 1 if n <= k else -(-n // k)


def preset_names() -> list[str]:
    """Every preset name `make_env` accepts, in the order of the paper's evaluation."""
    return [f"{s}-{c}" for s in SCALES for c in CONDITIONS]


def _read_preset_file(stem: str) -> dict[str, Any]:
    path = resources.files("samarl.env").joinpath("presets").joinpath(f"{stem}.toml")
    try:
        return tomllib.loads(path.read_text())
    except FileNotFoundError as exc:  # pragma: no cover - packaging error
        raise ConfigError(f"preset file {stem}.toml is missing from the package") from exc


def _split_name(preset: str) -> tuple[str, str]:
    scale, _, condition = preset.partition("-")
    condition = condition or "calm"
    if scale not in SCALES or condition not in CONDITIONS:
        raise ConfigError(
            f"unknown preset {preset!r}; allowed: {', '.join(preset_names())} "
            f"(a bare scale such as '4v2' means '<scale>-calm')"
        )
    return scale, condition


def deep_merge(base: dict[str, Any], update: Mapping[str, Any]) -> dict[str, Any]:
    """Recursively merge `update` into a copy of `base` (mappings merge, everything else replaces)."""
    out = copy.deepcopy(base)
    for key, value in update.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), dict):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def dotted_to_nested(overrides: Mapping[str, Any]) -> dict[str, Any]:
    """``{"reward.w_track": 2.0}`` -> ``{"reward": {"w_track": 2.0}}``; nested values pass through."""
    nested: dict[str, Any] = {}
    for key, value in overrides.items():
        parts = key.split(".")
        if any(not p for p in parts):
            raise ConfigError(f"override key {key!r} has an empty part; write it as section.field")
        node = nested
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"override {key!r} conflicts with another override of {part!r}")
        leaf = value
        if isinstance(value, Mapping):
            leaf = dotted_to_nested(value)
        if isinstance(node.get(parts[-1]), dict) and isinstance(leaf, dict):
            node[parts[-1]] = deep_merge(node[parts[-1]], leaf)
        else:
            node[parts[-1]] = leaf
    return nested


def parse_cli_override(text: str) -> tuple[str, Any]:
    """Parse ``section.field=value`` from the command line; the value is read as JSON when it can be.

    ``reward.w_track=2`` gives 2, ``world.auv.dynamics=particle`` gives the string ``"particle"``,
    ``episode.target_distance_m=[50,80]`` gives a list.
    """
    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise ConfigError(f"override {text!r} is not of the form section.field=value")
    raw = raw.strip()
    lowered = raw.lower()
    if lowered in ("true", "false"):
        return key.strip(), lowered == "true"
    try:
        return key.strip(), json.loads(raw)
    except json.JSONDecodeError:
        return key.strip(), raw


def format_validation_error(source: str, exc: ValidationError, model: type[StrictModel]) -> str:
    """A `ConfigError` message from pydantic's errors: per error the field, the value given and
    what is allowed (for an unknown key, the keys allowed there)."""
    lines = [f"invalid configuration ({source}):"]
    for err in exc.errors():
        loc = ".".join(str(p) for p in err["loc"])
        value = err.get("input")
        msg = err["msg"]
        if err["type"] == "extra_forbidden":
            allowed = _allowed_keys(model, err["loc"][:-1])
            lines.append(f"  {loc}: unknown key" + (f"; allowed keys here: {', '.join(allowed)}" if allowed else ""))
            continue
        shown = json.dumps(value, default=str) if not isinstance(value, dict) else "{...}"
        lines.append(f"  {loc or '<root>'} = {shown}: {msg}")
    return "\n".join(lines)


def _allowed_keys(model: type[StrictModel], loc: tuple[Any, ...]) -> list[str]:
    """The keys (aliases where a field has one) of the model at `loc`, through mappings of models
    (`dict[str, Model]`: a key there selects an entry); none where `loc` leads elsewhere."""
    current: Any = model
    for part in loc:
        if typing.get_origin(current) in (dict, collections.abc.Mapping):
            current = typing.get_args(current)[1]
            continue
        fields = getattr(current, "model_fields", {})
        field = fields.get(part) or next((f for f in fields.values() if f.alias == part), None)
        if field is None:
            return []
        current = field.annotation
    return sorted(field.alias or name for name, field in getattr(current, "model_fields", {}).items())


def validate_config(data: Mapping[str, Any], source: str = "configuration") -> ScenarioConfig:
    """Validate a nested mapping into a `ScenarioConfig`, or raise `ConfigError` naming what is wrong."""
    try:
        return ScenarioConfig.model_validate(dict(data))
    except ValidationError as exc:
        raise ConfigError(format_validation_error(source, exc, ScenarioConfig)) from None


def load_config(
    preset: str | ScenarioConfig | Mapping[str, Any] = "4v2-calm",
    overrides: Mapping[str, Any] | None = None,
) -> ScenarioConfig:
    """Resolve a preset name (or a config, or a mapping) plus overrides into a validated config.

    Overrides may be nested (``{"reward": {"w_track": 2.0}}``) or dotted (``{"reward.w_track": 2.0}``).
    """
    if isinstance(preset, ScenarioConfig):
        data, source = preset.model_dump(), preset.name
    elif isinstance(preset, Mapping):
        data, source = dict(preset), "mapping"
    elif isinstance(preset, str):
        scale, condition = _split_name(preset)
        data = deep_merge(_read_preset_file(scale), _read_preset_file(condition))
        data["name"] = f"{scale}-{condition}"
        source = f"preset {data['name']!r}"
    else:
        raise ConfigError(f"preset must be a preset name, a ScenarioConfig or a mapping, got {type(preset).__name__}")
    if overrides:
        data = deep_merge(data, dotted_to_nested(overrides))
        source += " with overrides"
    return validate_config(data, source)


def load_config_file(path: str, overrides: Mapping[str, Any] | None = None) -> ScenarioConfig:
    """Load a TOML or JSON scenario file (optionally ``preset = "4v2-calm"`` as its base)."""
    try:
        with open(path, "rb") as fh:
            raw = fh.read()
    except OSError as exc:
        raise ConfigError(f"cannot read configuration file {path}: {exc.strerror}") from None
    try:
        data = json.loads(raw) if path.endswith(".json") else tomllib.loads(raw.decode())
    except (json.JSONDecodeError, tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(
            f"configuration file {path} is not valid {'JSON' if path.endswith('.json') else 'TOML'}: {exc}"
        ) from None
    base = data.pop("preset", None)
    if base is not None:
        merged = deep_merge(load_config(base).model_dump(), data)
        return load_config(merged, overrides)
    return load_config(data, overrides)


Condition = Literal["calm", "interfered"]
