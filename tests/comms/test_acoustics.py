"""Sound speed and ambient noise against their published forms and the budget of docs/communication.md."""

from __future__ import annotations

import math

import pytest

from samarl.world import acoustics as ac


def test_mackenzie_matches_its_published_check_value():
    # Check value of Mackenzie's nine-term equation: 1718.774 m/s at T = 40 degC, S = 40 ppt, D = 10 km.
    assert float(ac.mackenzie_sound_speed_m_s(40.0, 40.0, 10000.0)) == pytest.approx(1718.774, abs=1e-3)


def test_sound_speed_rises_with_temperature_and_depth():
    c = lambda t, d: float(ac.mackenzie_sound_speed_m_s(t, 35.0, d))  # noqa: E731
    assert c(20.0, 50.0) > c(10.0, 50.0)
    assert c(10.0, 1000.0) > c(10.0, 50.0)


def test_wind_noise_at_25_khz_matches_the_spec_budget():
    # docs/communication.md: about 35 dB re uPa^2/Hz at 3 m/s, about 48 at 12 m/s.
    assert float(ac.wind_noise_psd_db(25.0, 3.0)) == pytest.approx(35.0, abs=0.5)
    assert float(ac.wind_noise_psd_db(25.0, 12.0)) == pytest.approx(48.0, abs=0.5)


def test_band_noise_matches_the_spec_budget():
    # docs/communication.md: over 5 kHz at 25 kHz, NL ~ 72 dB calm (w = 3) and ~ 85 dB interfered (w = 12, s = 0.8).
    assert ac.band_noise_level_db(22.5, 27.5, 0.5, 3.0) == pytest.approx(72.0, abs=0.5)
    assert ac.band_noise_level_db(22.5, 27.5, 0.8, 12.0) == pytest.approx(85.0, abs=0.5)


def test_narrow_band_noise_is_the_spectrum_plus_ten_log_bandwidth():
    psd = float(ac.ambient_noise_psd_db(25.0, 0.5, 3.0))
    assert ac.band_noise_level_db(24.995, 25.005, 0.5, 3.0) == pytest.approx(psd + 10 * math.log10(10.0), abs=0.01)


def test_noise_components_dominate_where_coates_says():
    # Turbulence below ~10 Hz, shipping ~10-100 Hz, wind ~0.1-100 kHz, thermal above ~100 kHz.
    f = [0.005, 0.05, 10.0, 500.0]
    parts = [
        ac.turbulence_noise_psd_db,
        lambda x: ac.shipping_noise_psd_db(x, 0.5),
        lambda x: ac.wind_noise_psd_db(x, 3.0),
        ac.thermal_noise_psd_db,
    ]
    for k, fk in enumerate(f):
        levels = [float(p(fk)) for p in parts]
        assert max(range(4), key=levels.__getitem__) == k, (fk, levels)


def test_empty_band_is_rejected():
    with pytest.raises(ValueError, match="0 < f_low < f_high"):
        ac.band_noise_level_db(25.0, 25.0, 0.5, 3.0)
