"""The acoustic channel: delay, link budget, loss mechanisms and the calibration of docs/communication.md."""

from __future__ import annotations

import math

import pytest
import torch

from samarl.comms import channel as ch
from samarl.comms.beacons import BeaconType, bit_length
from samarl.comms.config import ChannelConfig
from samarl.env.config import load_config

CALM = load_config("4v2-calm").network.channel
INTERFERED = load_config("4v2-interfered").network.channel
# The longest beacon of the paper presets: 6v3's Loc_Request (6 tasks, 3 estimates).
LONGEST_BITS = bit_length(BeaconType.LOC_REQUEST, n_tasks=6, n_estimates=3)
N_MC = 200_000


def _delivery_ratio(
    cfg: ChannelConfig, distance_m: float, bits: int = LONGEST_BITS, seed: int = 0
) -> tuple[float, float]:
    """Monte Carlo delivery ratio over N_MC independent links, and its standard error."""
    gen = torch.Generator().manual_seed(seed)
    delivered, _, _ = ch.sample_delivery(torch.full((N_MC,), distance_m), bits, cfg, gen)
    p = delivered.float().mean().item()
    return p, math.sqrt(max(p * (1 - p), 1e-12) / N_MC)


def test_delay_equals_range_over_sound_speed():
    d = torch.tensor([0.0, 150.0, 863.0, 2000.0])
    c = ch.sound_speed_m_s(CALM)
    assert torch.allclose(ch.propagation_delay_s(d, CALM), d / c)
    assert ch.sound_speed_m_s(CALM.model_copy(update={"sound_speed": "fixed"})) == 1500.0


def test_mackenzie_sound_speed_is_used_by_default():
    assert ch.sound_speed_m_s(CALM) == pytest.approx(1490.6, abs=0.1)  # 10 degC, 35 ppt, 50 m


def test_transmission_loss_at_300_m_matches_the_spec_budget():
    # docs/communication.md: TL(300 m) ~ 39 dB with k = 1.5 and Thorp at 25 kHz.
    assert ch.transmission_loss_db(torch.tensor(300.0), CALM).item() == pytest.approx(39.0, abs=0.2)


def test_ambient_noise_of_calm_and_interfered_matches_the_spec_budget():
    assert ch.ambient_noise_level_db(CALM) == pytest.approx(72.0, abs=0.5)
    assert ch.ambient_noise_level_db(INTERFERED) == pytest.approx(85.0, abs=0.5)


def test_bit_error_rates_follow_the_modulation_laws():
    ebn0 = torch.tensor(10 ** (9.6 / 10))
    assert ch.bit_error_rate(ebn0, "bpsk").item() == pytest.approx(1.0e-5, rel=0.05)  # the textbook 9.6 dB point
    assert ch.bit_error_rate(ebn0, "bfsk").item() == pytest.approx(0.5 * math.exp(-ebn0.item() / 2), rel=1e-5)


def test_awgn_alone_is_a_cliff():
    awgn = CALM.model_copy(update={"multipath_ceiling_db": None})
    d = torch.linspace(100.0, 20000.0, 20000)
    p = ch.packet_success_probability(d, LONGEST_BITS, awgn)
    r_good = d[p > 0.999].max().item()
    r_lost = d[p < 0.02].min().item()
    # From 99.9 % to 2 % within 15 % more range (absorption is steep at 25 kHz) ...
    assert r_good < r_lost < 1.15 * r_good
    # ... and inside the arenas of the presets, AWGN loses nothing at all.
    assert p[d <= 2900.0].min().item() > 0.9999


def test_delivery_falls_with_range():
    near, se_near = _delivery_ratio(INTERFERED, 200.0)
    far, se_far = _delivery_ratio(INTERFERED, 2000.0)
    assert near - far > 6 * (se_near + se_far)


def test_delivery_falls_with_wind():
    # Ambient noise matters where the signal is weak; at short range bursts and multipath dominate.
    windy = CALM.model_copy(update={"wind_m_s": 15.0})
    calm, se_calm = _delivery_ratio(CALM, 2500.0)
    loud, se_loud = _delivery_ratio(windy, 2500.0)
    assert calm - loud > 6 * (se_calm + se_loud)


def test_success_probability_falls_with_range_and_noise_at_any_fading_gain():
    d = torch.linspace(10.0, 5000.0, 200)
    low_gain = torch.tensor(0.05)
    p = ch.packet_success_probability(d, LONGEST_BITS, CALM, fading_gain=low_gain)
    p_loud = ch.packet_success_probability(d, LONGEST_BITS, INTERFERED, fading_gain=low_gain)
    assert bool((p[1:] <= p[:-1] + 1e-7).all())
    assert bool((p_loud <= p + 1e-7).all()) and bool((p_loud < p - 1e-3).any())


def test_calm_channel_delivers_at_least_95_percent_at_300_m():
    p, se = _delivery_ratio(CALM, 300.0)
    assert p - 4 * se >= 0.95, p


def test_interfered_channel_delivers_visibly_fewer_at_300_m():
    calm, se_calm = _delivery_ratio(CALM, 300.0)
    loud, se_loud = _delivery_ratio(INTERFERED, 300.0)
    assert calm - loud > 0.03 and calm - loud > 6 * (se_calm + se_loud), (calm, loud)


def test_blocked_packet_is_lost():
    gen = torch.Generator().manual_seed(0)
    d = torch.full((2, 3, 3), 50.0)
    blocked = torch.zeros(2, 3, 3, dtype=torch.bool)
    blocked[1, 0, 2] = True
    no_loss = CALM.model_copy(update={"fading": "none", "burst_fraction": 0.0})
    delivered, _, _ = ch.sample_delivery(d, 200, no_loss, gen, blocked=blocked)
    assert not delivered[1, 0, 2] and bool(delivered[~blocked].all())


def test_half_duplex_receiver_that_transmits_loses_the_packet():
    gen = torch.Generator().manual_seed(0)
    no_loss = CALM.model_copy(update={"fading": "none", "burst_fraction": 0.0})
    d = torch.full((4, 4), 50.0)  # [tx, rx]
    busy = torch.tensor([False, True, False, False]).view(1, 4)  # receiver 1 is sending
    delivered, _, _ = ch.sample_delivery(d, 200, no_loss, gen, receiver_transmitting=busy)
    assert not bool(delivered[:, 1].any()) and bool(delivered[:, [0, 2, 3]].all())
    full_duplex = no_loss.model_copy(update={"half_duplex": False})
    delivered, _, _ = ch.sample_delivery(d, 200, full_duplex, gen, receiver_transmitting=busy)
    assert bool(delivered.all())


def test_rician_and_rayleigh_gains_have_unit_mean_and_the_right_deep_fades():
    gen = torch.Generator().manual_seed(0)
    rayleigh = ch.sample_fading_gain((400_000,), CALM.model_copy(update={"fading": "rayleigh"}), gen, "cpu")
    rician = ch.sample_fading_gain((400_000,), CALM, gen, "cpu")
    assert rayleigh.mean().item() == pytest.approx(1.0, abs=0.01) and rician.mean().item() == pytest.approx(
        1.0, abs=0.01
    )
    # Rayleigh power is exponential: P(g < 0.1) = 1 - e^-0.1; a direct path (K = 4) makes deep fades rarer.
    assert (rayleigh < 0.1).float().mean().item() == pytest.approx(1 - math.exp(-0.1), abs=0.003)
    assert (rician < 0.1).float().mean().item() < 0.25 * (rayleigh < 0.1).float().mean().item()


def test_burst_state_persists_across_packets():
    gen = torch.Generator().manual_seed(0)
    state = ch.GilbertElliottState.stationary((40_000,), INTERFERED, gen, "cpu")
    history = []
    for _ in range(25):
        state = ch.step_gilbert_elliott(state, INTERFERED, gen)
        history.append(state.bad)
    bad = torch.stack(history)  # [T, links]
    share = bad.float().mean().item()
    stay = (bad[1:] & bad[:-1]).float().sum() / bad[:-1].float().sum()
    assert share == pytest.approx(INTERFERED.burst_fraction, abs=0.005)
    assert stay.item() == pytest.approx(1 - 1 / INTERFERED.burst_mean_packets, abs=0.01)


def test_losses_come_in_bursts():
    gen = torch.Generator().manual_seed(0)
    d = torch.full((20_000,), 1000.0)
    state, lost = None, []
    for _ in range(10):
        delivered, _, state = ch.sample_delivery(d, LONGEST_BITS, INTERFERED, gen, ge_state=state)
        lost.append(~delivered)
    lost_t = torch.stack(lost)
    p_loss = lost_t.float().mean().item()
    p_loss_after_loss = ((lost_t[1:] & lost_t[:-1]).float().sum() / lost_t[:-1].float().sum()).item()
    assert p_loss_after_loss > 2.5 * p_loss


def test_same_seed_gives_the_same_deliveries():
    d = torch.rand(8, 6, 6, generator=torch.Generator().manual_seed(5)) * 2000
    a = ch.sample_delivery(d, 300, INTERFERED, torch.Generator().manual_seed(9))
    b = ch.sample_delivery(d, 300, INTERFERED, torch.Generator().manual_seed(9))
    assert torch.equal(a[0], b[0]) and torch.equal(a[2].bad, b[2].bad)


def test_burst_state_of_the_wrong_shape_is_rejected():
    gen = torch.Generator().manual_seed(0)
    state = ch.GilbertElliottState.stationary((3,), CALM, gen, "cpu")
    with pytest.raises(ValueError, match="ge_state.bad has shape"):
        ch.sample_delivery(torch.ones(4), 100, CALM, gen, ge_state=state)


def test_band_reaching_below_zero_hz_is_a_config_error():
    with pytest.raises(ValueError, match="bandwidth_khz"):
        ChannelConfig(carrier_khz=2.0, bandwidth_khz=5.0)
