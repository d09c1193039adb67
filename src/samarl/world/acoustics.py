"""Sound in sea water: absorption, sound speed and ambient noise, shared by sonar and modems.

Frequencies are in kHz, as in the empirical formulas; noise spectra are power spectral densities
in dB re 1 uPa^2/Hz, band levels in dB re 1 uPa.
"""

from __future__ import annotations

import functools
import math

import torch


def thorp_absorption_db_per_km(frequency_khz: torch.Tensor | float) -> torch.Tensor:
    """Thorp (1967) absorption a(f) [dB/km], f in kHz, as in Stojanovic (2007), eq. 3."""
    f2 = torch.as_tensor(frequency_khz, dtype=torch.float32) ** 2
    return 0.11 * f2 / (1.0 + f2) + 44.0 * f2 / (4100.0 + f2) + 2.75e-4 * f2 + 0.003


@functools.lru_cache(maxsize=64)
def thorp_db_per_km(frequency_khz: float) -> float:
    """`thorp_absorption_db_per_km` at one frequency of the configuration, as a float, computed once:
    the sonar and the channel need it at every step."""
    return float(thorp_absorption_db_per_km(frequency_khz))


def mackenzie_sound_speed_m_s(
    temperature_c: torch.Tensor | float, salinity_ppt: torch.Tensor | float, depth_m: torch.Tensor | float
) -> torch.Tensor:
    """Mackenzie (1981) nine-term sound speed c(T, S, D) [m/s].

    Valid for T in [-2, 30] degC, S in [25, 40] ppt, D in [0, 8000] m (Mackenzie 1981, JASA 70(3)).
    """
    t = torch.as_tensor(temperature_c, dtype=torch.float64)
    s = torch.as_tensor(salinity_ppt, dtype=torch.float64) - 35.0
    d = torch.as_tensor(depth_m, dtype=torch.float64)
    return (
        1448.96
        + 4.591 * t
        - 5.304e-2 * t**2
        + 2.374e-4 * t**3
        + 1.340 * s
        + 1.630e-2 * d
        + 1.675e-7 * d**2
        - 1.025e-2 * t * s
        - 7.139e-13 * t * d**3
    )


# Ambient noise spectra of Coates (1990) in the form of Stojanovic (2007); f in kHz.
def turbulence_noise_psd_db(frequency_khz: torch.Tensor | float) -> torch.Tensor:
    """Turbulence: 10 log Nt(f) = 17 - 30 log f; dominant below ~10 Hz."""
    f = torch.as_tensor(frequency_khz, dtype=torch.float64)
    return 17.0 - 30.0 * torch.log10(f)


def shipping_noise_psd_db(frequency_khz: torch.Tensor | float, shipping: float) -> torch.Tensor:
    """Distant shipping, activity s in [0, 1]: 10 log Ns(f) = 40 + 20(s - 0.5) + 26 log f - 60 log(f + 0.03)."""
    f = torch.as_tensor(frequency_khz, dtype=torch.float64)
    return 40.0 + 20.0 * (shipping - 0.5) + 26.0 * torch.log10(f) - 60.0 * torch.log10(f + 0.03)


def wind_noise_psd_db(frequency_khz: torch.Tensor | float, wind_m_s: float) -> torch.Tensor:
    """Surface agitation by wind w [m/s]: 10 log Nw(f) = 50 + 7.5 w^(1/2) + 20 log f - 40 log(f + 0.4)."""
    f = torch.as_tensor(frequency_khz, dtype=torch.float64)
    return 50.0 + 7.5 * math.sqrt(wind_m_s) + 20.0 * torch.log10(f) - 40.0 * torch.log10(f + 0.4)


def thermal_noise_psd_db(frequency_khz: torch.Tensor | float) -> torch.Tensor:
    """Thermal noise: 10 log Nth(f) = -15 + 20 log f; dominant above ~100 kHz."""
    f = torch.as_tensor(frequency_khz, dtype=torch.float64)
    return -15.0 + 20.0 * torch.log10(f)


def ambient_noise_psd_db(frequency_khz: torch.Tensor | float, shipping: float, wind_m_s: float) -> torch.Tensor:
    """Total ambient noise N(f) = Nt + Ns + Nw + Nth (powers add), dB re 1 uPa^2/Hz."""
    parts = torch.stack(
        [
            turbulence_noise_psd_db(frequency_khz),
            shipping_noise_psd_db(frequency_khz, shipping),
            wind_noise_psd_db(frequency_khz, wind_m_s),
            thermal_noise_psd_db(frequency_khz),
        ]
    )
    return 10.0 * torch.log10(torch.sum(10.0 ** (parts / 10.0), dim=0))


def band_noise_level_db(
    f_low_khz: float, f_high_khz: float, shipping: float, wind_m_s: float, n_points: int = 257
) -> float:
    """Noise level NL [dB re 1 uPa] in the band [f_low, f_high]: 10 log10 of the integral of N(f) df, df in Hz.

    Trapezoidal rule on `n_points` frequencies; the spectra are smooth, so 257 points are exact to
    well below 0.01 dB for the bands of acoustic modems.
    """
    if not 0.0 < f_low_khz < f_high_khz:
        raise ValueError(f"band [{f_low_khz}, {f_high_khz}] kHz must satisfy 0 < f_low < f_high")
    f_khz = torch.linspace(f_low_khz, f_high_khz, n_points, dtype=torch.float64, device="cpu")  # it returns a float
    psd_per_hz = 10.0 ** (ambient_noise_psd_db(f_khz, shipping, wind_m_s) / 10.0)
    power = torch.trapezoid(psd_per_hz, f_khz * 1000.0)
    return float(10.0 * torch.log10(power))
