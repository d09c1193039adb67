"""Configuration loads presets, applies overrides, and rejects bad input with a clear message."""

import pytest
from pydantic import ValidationError

from samarl.env.config import ConfigError, load_config, load_config_file, parse_cli_override, preset_names


def test_every_preset_loads_with_its_team_sizes():
    sizes = {"4v2": (4, 2), "6v3": (6, 3), "12v4": (12, 4), "24v8": (24, 8), "48v16": (48, 16)}
    for name in preset_names():
        cfg = load_config(name)
        assert (cfg.episode.n_auvs, cfg.episode.n_targets) == sizes[name.split("-")[0]]
        assert cfg.name == name


def test_interfered_preset_has_stronger_current_and_noisier_sonar():
    calm, rough = load_config("12v4-calm"), load_config("12v4-interfered")
    assert rough.world.currents.max_speed_m_s > calm.world.currents.max_speed_m_s
    assert rough.world.currents.vortex_count == 3 and calm.world.currents.vortex_count == 0
    assert rough.perception.active.noise_scale == 2 * calm.perception.active.noise_scale


def test_bare_scale_means_calm():
    assert load_config("4v2").name == "4v2-calm"


def test_dotted_and_nested_overrides_agree():
    a = load_config("4v2", {"reward.w_track": 2.0})
    b = load_config("4v2", {"reward": {"w_track": 2.0}})
    assert a.reward.w_track == b.reward.w_track == 2.0


def test_cli_override_parses_numbers_strings_lists_and_bools():
    assert parse_cli_override("reward.w_track=2") == ("reward.w_track", 2)
    assert parse_cli_override("world.auv.dynamics=particle") == ("world.auv.dynamics", "particle")
    assert parse_cli_override("episode.target_distance_m=[50, 80]") == ("episode.target_distance_m", [50, 80])
    assert parse_cli_override("perception.passive.enabled=false") == ("perception.passive.enabled", False)


def _error(preset="4v2", **overrides) -> str:
    with pytest.raises(ConfigError) as info:
        load_config(preset, overrides)
    return str(info.value)


def test_unknown_preset_lists_the_allowed_ones():
    with pytest.raises(ConfigError, match="allowed: 4v2-calm"):
        load_config("5v5-stormy")


def test_unknown_key_names_the_key_and_the_allowed_keys():
    msg = _error(**{"reward.w_trak": 1.0})
    assert "reward.w_trak" in msg and "w_track" in msg


def test_value_out_of_range_names_field_and_value():
    msg = _error(**{"reward.w_track": -1.0})
    assert "reward.w_track = -1.0" in msg and "greater than or equal to 0" in msg


def test_negative_target_speed_is_rejected():
    msg = _error(**{"world.targets.speed_min_m_s": -0.5})
    assert "world.targets.speed_min_m_s" in msg


def test_target_faster_than_auvs_is_rejected():
    msg = _error(**{"world.targets.speed_max_m_s": 3.0})
    assert "slower than the AUVs" in msg


def test_more_auvs_per_cluster_than_tdma_slots_is_rejected():
    msg = _error(**{"network.max_cluster_size": 8})
    assert "max_cluster_size=8" in msg and "loc_reply_slots=5" in msg


def test_arena_smaller_than_an_obstacle_is_rejected():
    msg = _error(**{"world.arena.size_m": 70.0})
    assert "too small for obstacles" in msg


def test_more_targets_than_auvs_is_rejected():
    msg = _error(**{"episode.n_targets": 5})
    assert "n_targets=5 exceeds n_auvs=4" in msg


def test_wrong_type_is_rejected():
    msg = _error(**{"world.auv.dynamics": "boat"})
    assert "'auv' or 'particle'" in msg


def test_inverted_depth_range_is_rejected():
    msg = _error(**{"world.arena.depth_min_m": 170.0})
    assert "depth_max_m=160.0 is shallower than depth_min_m=170.0" in msg


def test_config_is_immutable():
    cfg = load_config("4v2")
    with pytest.raises(ValidationError, match="frozen"):
        cfg.reward.w_track = 3.0  # type: ignore[misc]


def test_bad_file_fails_with_its_name(tmp_path):
    bad = tmp_path / "broken.toml"
    bad.write_text("[reward\nw_track = 1")
    with pytest.raises(ConfigError, match="broken.toml is not valid TOML"):
        load_config_file(str(bad))


def test_file_with_base_preset_and_overrides(tmp_path):
    f = tmp_path / "mine.toml"
    f.write_text('preset = "12v4-interfered"\n[reward]\nw_track = 1.5\n')
    cfg = load_config_file(str(f))
    assert cfg.episode.n_auvs == 12 and cfg.reward.w_track == 1.5 and cfg.world.currents.vortex_count == 3


def test_missing_file_is_reported():
    with pytest.raises(ConfigError, match="cannot read configuration file"):
        load_config_file("/nonexistent/samarl.toml")
