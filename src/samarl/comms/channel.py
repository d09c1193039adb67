"""Physical acoustic channel per packet and directed link, batched over any leading axes (docs/communication.md).

Link budget (Urick 1983; Stojanovic 2007): SNR = SL - TL(d) - NL, Eb/N0 = SNR * B / R, bit errors
from the modulation, packet error 1 - (1 - BER)^bits. Multipath fading scales the received power of
each packet (Rician or Rayleigh block fading); a two-state Gilbert-Elliott chain per link models
impulsive noise bursts (snapping shrimp, breaking waves, a passing vessel) that raise the noise
for a few packets in a row; obstacle shadowing and half-duplex reception are input masks.

Every tensor argument broadcasts against `distance_m` ([..., links], e.g. [B, N_tx, N_rx]);
randomness comes only from the `generator` passed in, drawn on the generator's device and then
moved, so one seed gives the same packets on any device.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import torch

from samarl.comms.config import ChannelConfig
from samarl.tensorstate import TensorState
from samarl.world.acoustics import band_noise_level_db, mackenzie_sound_speed_m_s, thorp_db_per_km
from samarl.world.tensorops import le

REFERENCE_RANGE_M = 1.0  # SL is referred to 1 m; closer than that TL is taken as 0 dB


def _rand(shape, generator: torch.Generator, device, normal: bool = False) -> torch.Tensor:
    draw = torch.randn if normal else torch.rand
    return draw(tuple(shape), generator=generator, device=generator.device).to(device)


def sound_speed_m_s(cfg: ChannelConfig) -> float:
    """c [m/s]: Mackenzie (1981) at the configured water, or the fixed value."""
    if cfg.sound_speed == "fixed":
        return cfg.fixed_sound_speed_m_s
    return _mackenzie(cfg.water_temperature_c, cfg.salinity_ppt, cfg.sound_speed_depth_m)


@functools.lru_cache(maxsize=64)
def _mackenzie(temperature_c: float, salinity_ppt: float, depth_m: float) -> float:
    # Cached, as _band_noise: a function of the configuration, needed every step.
    return float(mackenzie_sound_speed_m_s(temperature_c, salinity_ppt, depth_m))


def propagation_delay_s(distance_m: torch.Tensor, cfg: ChannelConfig) -> torch.Tensor:
    """Straight-ray delay d / c [s], same shape as distance_m."""
    return distance_m / sound_speed_m_s(cfg)


def transmission_loss_db(distance_m: torch.Tensor, cfg: ChannelConfig) -> torch.Tensor:
    """TL = k 10 log10(d) + (d / 1000) a(f) [dB], Thorp's a(f) in dB/km (Urick 1983; Stojanovic 2007)."""
    d = distance_m.clamp_min(REFERENCE_RANGE_M)
    alpha = thorp_db_per_km(cfg.carrier_khz)
    return cfg.spreading_factor * 10.0 * torch.log10(d) + d / 1000.0 * alpha


def ambient_noise_level_db(cfg: ChannelConfig) -> float:
    """NL [dB re 1 uPa] over [f_c - B/2, f_c + B/2]: Coates' spectra integrated (Stojanovic 2007)."""
    return _band_noise(cfg.carrier_khz, cfg.bandwidth_khz, cfg.shipping, cfg.wind_m_s)


@functools.lru_cache(maxsize=64)
def _band_noise(carrier_khz: float, bandwidth_khz: float, shipping: float, wind_m_s: float) -> float:
    # Cached: the integral depends on the configuration only, and sample_delivery runs every step.
    return band_noise_level_db(carrier_khz - bandwidth_khz / 2.0, carrier_khz + bandwidth_khz / 2.0, shipping, wind_m_s)


def noise_level_db(cfg: ChannelConfig, burst_psd_db: torch.Tensor | float | None = None) -> torch.Tensor:
    """NL [dB re 1 uPa] in the band: ambient plus, during a burst, impulsive noise flat at burst_psd_db.

    burst_psd_db: [...] spectral level of the burst [dB re 1 uPa^2/Hz], -inf (or None) where none;
    powers add.
    """
    ambient = ambient_noise_level_db(cfg)
    if burst_psd_db is None:
        return torch.as_tensor(ambient)
    burst_band_db = torch.as_tensor(burst_psd_db) + 10.0 * math.log10(cfg.bandwidth_khz * 1000.0)
    return 10.0 * torch.log10(10.0 ** (ambient / 10.0) + 10.0 ** (burst_band_db / 10.0))


def mean_ebn0_db(
    distance_m: torch.Tensor, cfg: ChannelConfig, burst_psd_db: torch.Tensor | float | None = None
) -> torch.Tensor:
    """Mean Eb/N0 [dB] = SL - TL - NL + 10 log10(B / R), before equalisation and fading."""
    processing_gain_db = 10.0 * math.log10(cfg.bandwidth_khz * 1000.0 / cfg.bit_rate_bps)
    nl = noise_level_db(cfg, burst_psd_db).to(distance_m.device, distance_m.dtype)
    return cfg.source_level_db - transmission_loss_db(distance_m, cfg) - nl + processing_gain_db


def effective_ebn0(
    distance_m: torch.Tensor, cfg: ChannelConfig, burst_psd_db: torch.Tensor | float | None = None
) -> torch.Tensor:
    """Linear mean Eb/N0 after equalisation: 1 / (1 / (Eb/N0)_noise + 1 / ceiling).

    Residual multipath interference grows with the received power, so however loud the signal,
    the equalised SNR saturates (Stojanovic & Preisig 2009; Preisig 2007): the ceiling is
    `multipath_ceiling_db`. None disables it (the pure AWGN budget).
    """
    ebn0 = 10.0 ** (mean_ebn0_db(distance_m, cfg, burst_psd_db) / 10.0)
    if cfg.multipath_ceiling_db is None:
        return ebn0
    return 1.0 / (1.0 / ebn0 + 10.0 ** (-cfg.multipath_ceiling_db / 10.0))


def bit_error_rate(ebn0: torch.Tensor, modulation: str) -> torch.Tensor:
    """BER of linear Eb/N0 on AWGN (Proakis & Salehi 2008): BPSK 0.5 erfc(sqrt(g)), non-coherent BFSK 0.5 exp(-g/2)."""
    if modulation == "bpsk":
        return 0.5 * torch.erfc(torch.sqrt(ebn0))
    if modulation == "bfsk":
        return 0.5 * torch.exp(-ebn0 / 2.0)
    raise ValueError(f"modulation={modulation!r}; allowed: 'bpsk', 'bfsk'")


def packet_success_probability(
    distance_m: torch.Tensor,
    bits: torch.Tensor | int,
    cfg: ChannelConfig,
    *,
    fading_gain: torch.Tensor | None = None,
    burst_psd_db: torch.Tensor | float | None = None,
) -> torch.Tensor:
    """P(packet decoded) = (1 - BER)^bits at Eb/N0 = effective_ebn0 * fading_gain (default gain 1).

    distance_m: [...]; bits, fading_gain (linear power gain) and burst_psd_db (see noise_level_db)
    broadcast to it.
    """
    ebn0 = effective_ebn0(distance_m, cfg, burst_psd_db)
    if fading_gain is not None:
        ebn0 = ebn0 * fading_gain
    bits_t = torch.as_tensor(bits, dtype=ebn0.dtype, device=ebn0.device)
    if cfg.modulation == "bpsk" and ebn0.dtype == torch.float32 and ebn0.device.type == "cpu":
        if bool(((bits_t >= 0) & (bits_t <= _SURE_BITS)).all()):
            return _bpsk_success(ebn0, bits_t)
    ber = bit_error_rate(ebn0, cfg.modulation)
    return torch.exp(bits_t * torch.log1p(-ber))  # (1 - BER)^bits without underflow of 1 - BER


# BPSK on CPU, float32, 0 <= bits <= _SURE_BITS: where BER <= _SURE_BER (every root = sqrt(Eb/N0) above
# _SURE_ROOT among them) the formula gives exactly 1.0. Checked on every such float32 through torch's
# kernels (body and tail): 0.5 erfc(r > 8) <= 5.7e-30, |log1p(-BER)| <= 8.9e-16, so |bits log1p(-BER)|
# <= 8.9e-10, whose exp is 1.0. Those links take 1.0 and skip the subnormals that make erfc, log1p
# and exp slow; every other link gets the same operations on the same values.
_SURE_ROOT, _SURE_BER, _SURE_BITS = 8.0, 2.0**-50, 1e6


def _bpsk_success(ebn0: torch.Tensor, bits_t: torch.Tensor) -> torch.Tensor:
    ber = 0.5 * torch.erfc(torch.sqrt(ebn0).clamp(max=_SURE_ROOT))  # unchanged wherever root <= _SURE_ROOT
    sure = le(ber, _SURE_BER)  # 0/1
    p = torch.exp(bits_t * torch.log1p(ber * (sure - 1.0)))  # log1p(-BER), and log1p(0) where sure
    return torch.lerp(p, torch.ones_like(p), sure)  # p in [0, 1] or NaN: exactly p or 1.0


def sample_fading_gain(
    shape: torch.Size | tuple[int, ...], cfg: ChannelConfig, generator: torch.Generator, device: torch.device | str
) -> torch.Tensor:
    """Per-packet power gain |h|^2 with E = 1: Rician h = sqrt(K/(K+1)) + CN(0, 1/(K+1)); K = 0 is Rayleigh.

    (Rice 1944; Stojanovic & Preisig 2009 for Rician/Rayleigh statistics of acoustic links.)
    """
    if cfg.fading == "none":
        return torch.ones(shape, device=device)
    k = 0.0 if cfg.fading == "rayleigh" else cfg.rician_k
    scatter = _rand((2, *shape), generator, device, normal=True) * math.sqrt(0.5 / (k + 1.0))
    return (math.sqrt(k / (k + 1.0)) + scatter[0]) ** 2 + scatter[1] ** 2


@dataclasses.dataclass
class GilbertElliottState(TensorState):
    """Burst state of every directed link: bad [B, ...] bool, True while a noise burst lasts."""

    bad: torch.Tensor

    @classmethod
    def stationary(
        cls,
        shape: torch.Size | tuple[int, ...],
        cfg: ChannelConfig,
        generator: torch.Generator,
        device: torch.device | str,
    ) -> "GilbertElliottState":
        """Draw every link from the chain's stationary law: P(bad) = burst_fraction."""
        return cls(bad=_rand(shape, generator, device) < cfg.burst_fraction)


def two_state_rates(share: float, mean_length: float) -> tuple[float, float]:
    """Transition probabilities (p_good->bad, p_bad->good) per draw of a two-state chain whose bad
    spells last `mean_length` draws on average and take `share` of the time in the long run.

    Gilbert (1960), Elliott (1963): a spell ends with probability 1/L per draw (mean length L), and
    p_gb = pi_B p_bg / (1 - pi_B) makes the stationary share of bad draws pi_B.
    """
    p_bg = 1.0 / mean_length
    return min(share * p_bg / (1.0 - share), 1.0), p_bg


def gilbert_elliott_rates(cfg: ChannelConfig) -> tuple[float, float]:
    """Per-packet transition probabilities (p_good->bad, p_bad->good) of the channel's noise bursts."""
    return two_state_rates(cfg.burst_fraction, cfg.burst_mean_packets)


def step_two_state(bad: torch.Tensor, p_gb: float, p_bg: float, generator: torch.Generator) -> torch.Tensor:
    """One draw later: good -> bad with p_gb, bad -> good with p_bg (bad [...] bool)."""
    u = _rand(bad.shape, generator, bad.device)
    return (bad & (u >= p_bg)) | (~bad & (u < p_gb))  # torch.where(bad, ., .), in bool ops


def step_gilbert_elliott(
    state: GilbertElliottState, cfg: ChannelConfig, generator: torch.Generator
) -> GilbertElliottState:
    """One packet later: good -> bad with p_gb, bad -> good with p_bg."""
    return GilbertElliottState(bad=step_two_state(state.bad, *gilbert_elliott_rates(cfg), generator))


def sample_delivery(
    distance_m: torch.Tensor,
    bits: torch.Tensor | int,
    cfg: ChannelConfig,
    generator: torch.Generator,
    *,
    blocked: torch.Tensor | None = None,
    receiver_transmitting: torch.Tensor | None = None,
    ge_state: GilbertElliottState | None = None,
) -> tuple[torch.Tensor, torch.Tensor, GilbertElliottState]:
    """Draw the fate of one packet on every link.

    distance_m: [...] float; bits: packet length, broadcast to it; blocked: [...] bool, an obstacle
    on the path (shadowed, lost); receiver_transmitting: [...] bool, the receiver sends in the same
    slot (lost if half-duplex); ge_state: burst state from the previous call (None: drawn from the
    stationary law). Returns delivered [...] bool, delay_s [...] (d / c, for every link) and the
    advanced burst state (same shape as distance_m).
    """
    device = distance_m.device
    if ge_state is None:
        ge_state = GilbertElliottState.stationary(distance_m.shape, cfg, generator, device)
    elif ge_state.bad.shape != distance_m.shape:
        raise ValueError(f"ge_state.bad has shape {tuple(ge_state.bad.shape)}, links have {tuple(distance_m.shape)}")
    else:
        ge_state = step_gilbert_elliott(ge_state, cfg, generator)
    gain = sample_fading_gain(distance_m.shape, cfg, generator, device)
    # Burst strength varies from packet to packet (distance to the noise source): log-normal level.
    level = cfg.burst_noise_psd_db + cfg.burst_noise_spread_db * _rand(distance_m.shape, generator, device, normal=True)
    burst_psd = torch.where(ge_state.bad, level, torch.full_like(level, -math.inf))
    p_success = packet_success_probability(distance_m, bits, cfg, fading_gain=gain, burst_psd_db=burst_psd)
    delivered = _rand(distance_m.shape, generator, device) < p_success
    if blocked is not None:
        delivered = delivered & ~blocked
    if receiver_transmitting is not None and cfg.half_duplex:
        delivered = delivered & ~receiver_transmitting
    return delivered, propagation_delay_s(distance_m, cfg), ge_state
