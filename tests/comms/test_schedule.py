"""The TDMA beacon cycle and the ALOHA collision model."""

from __future__ import annotations

import math

import pytest
import torch

from samarl.comms.beacons import BeaconType, bit_length
from samarl.comms.channel import propagation_delay_s, sound_speed_m_s
from samarl.comms.config import NetworkConfig, ScheduleConfig
from samarl.comms.schedule import (
    ScheduleError,
    aloha_collisions,
    aloha_start_times,
    build_schedule,
    required_cycle_s,
)

ROOMY = NetworkConfig(schedule=ScheduleConfig(cycle_s=20.0))


def _12v4(cfg: NetworkConfig = ROOMY):
    return build_schedule(2, [6, 6], 2, 600.0, 160.0, cfg)


def test_cycle_order_is_glo_request_loc_request_loc_replies_glo_reply():
    kinds = [s.beacon for s in _12v4().slots]
    expected = [BeaconType.GLO_REQUEST] * 2 + [BeaconType.LOC_REQUEST] * 2 + [BeaconType.LOC_REPLY] * 10
    assert kinds == expected + [BeaconType.GLO_REPLY] * 2


def test_each_follower_gets_one_loc_reply_slot():
    replies = [(s.cluster, s.follower) for s in _12v4().slots if s.beacon == BeaconType.LOC_REPLY]
    assert replies == [(c, f) for c in range(2) for f in range(5)]


def test_slot_is_airtime_of_the_codec_bits_plus_guard_for_the_arena_diagonal():
    sched = _12v4()
    loc_request = next(s for s in sched.slots if s.beacon == BeaconType.LOC_REQUEST)
    assert loc_request.bits == bit_length(BeaconType.LOC_REQUEST, n_tasks=6, n_estimates=2)
    assert loc_request.airtime_s == pytest.approx(loc_request.bits / ROOMY.channel.bit_rate_bps)
    diagonal = math.sqrt(2 * 600.0**2 + 160.0**2)
    assert loc_request.guard_s == pytest.approx(diagonal / sound_speed_m_s(ROOMY.channel))


def test_slots_follow_each_other_without_overlap():
    slots = _12v4().slots
    assert slots[0].start_s == 0.0
    for a, b in zip(slots, slots[1:]):
        assert b.start_s == pytest.approx(a.end_s)


def test_infeasible_cycle_fails_with_the_numbers_in_the_message():
    with pytest.raises(ScheduleError) as err:
        _12v4(NetworkConfig())  # the 4 s default
    msg = str(err.value)
    needed = required_cycle_s(2, [6, 6], 2, 600.0, 160.0, NetworkConfig())
    assert f"needs {needed:.3f} s" in msg and "cycle_s=4 s" in msg and "16 slots" in msg
    assert "Loc_Reply 0.224 s (224 bits)" in msg and "guard of 0.579 s per slot" in msg


def test_shorter_guard_range_shortens_the_cycle():
    near = NetworkConfig(schedule=ScheduleConfig(cycle_s=20.0, guard_range_m=200.0))
    assert _12v4(near).used_s < _12v4().used_s
    assert _12v4(near).guard_s == pytest.approx(200.0 / sound_speed_m_s(near.channel))


def test_more_followers_than_reply_slots_is_a_schedule_error():
    with pytest.raises(ScheduleError, match="7 followers but schedule.loc_reply_slots=5"):
        build_schedule(1, [8], 2, 600.0, 160.0, ROOMY)


def test_cluster_counts_must_agree():
    with pytest.raises(ScheduleError, match="n_clusters=2"):
        build_schedule(2, [6], 2, 600.0, 160.0, ROOMY)


def _two_senders(start_b: float):
    """Nodes 0 and 1 send 0.2 s packets to node 2, which is 150 m from both."""
    start = torch.tensor([0.0, start_b, 5.0])
    duration = torch.tensor([0.2, 0.2, 0.2])
    delay = torch.full((3, 3), 150.0 / 1500.0).fill_diagonal_(0.0)
    return start, duration, delay


def test_aloha_overlapping_arrivals_collide_at_the_receiver():
    lost = aloha_collisions(*_two_senders(start_b=0.1))
    assert lost[0, 2] and lost[1, 2]


def test_aloha_transmissions_apart_do_not_collide():
    lost = aloha_collisions(*_two_senders(start_b=0.5))
    assert not lost[0, 2] and not lost[1, 2]


def test_aloha_half_duplex_sender_misses_what_arrives_while_it_sends():
    start, duration, delay = _two_senders(start_b=0.1)
    lost = aloha_collisions(start, duration, delay)
    # 0's packet reaches 1 over [0.1, 0.3] while 1 sends; 1's reaches 0 over [0.2, 0.4], after 0 is done.
    assert lost[0, 1] and not lost[1, 0]
    no_hd = aloha_collisions(start, duration, delay, half_duplex=False)
    assert not no_hd[0, 1]


def test_aloha_silent_or_shadowed_nodes_do_not_interfere():
    start, duration, delay = _two_senders(start_b=0.1)
    silent = aloha_collisions(start, duration, delay, active=torch.tensor([True, False, True]))
    assert not silent[0, 2]
    shadow = torch.ones(3, 3, dtype=torch.bool)
    shadow[1, 2] = False  # node 1's signal does not reach node 2
    lost = aloha_collisions(start, duration, delay, interferes=shadow)
    assert not lost[0, 2]


def test_aloha_collisions_are_batched_over_leading_axes():
    start, duration, delay = _two_senders(start_b=0.1)
    far_start, _, _ = _two_senders(start_b=0.5)
    batch = aloha_collisions(torch.stack([start, far_start]), duration.expand(2, 3), delay.expand(2, 3, 3))
    assert batch.shape == (2, 3, 3) and batch[0, 0, 2] and not batch[1, 0, 2]


def _tdma_collisions(cfg: NetworkConfig, seed: int = 0) -> int:
    """Collisions of the 12v4 table at the true delays, AUVs and USV placed at random in the arena."""
    sched = build_schedule(2, [6, 6], 2, 600.0, 160.0, cfg)
    gen = torch.Generator().manual_seed(seed)
    n_worlds, n = 256, 13  # node 0: USV; 1..6 cluster 0; 7..12 cluster 1
    pos = torch.rand(n_worlds, n, 3, generator=gen) * torch.tensor([600.0, 600.0, -160.0]) - torch.tensor(
        [300.0, 300.0, 0.0]
    )
    pos[:, 0, 2] = 0.0
    delay = propagation_delay_s(torch.cdist(pos, pos), cfg.channel)  # [W, tx, rx]
    start = torch.zeros(n_worlds, n)
    duration = torch.zeros(n_worlds, n)
    # One Loc_Reply window: every follower transmits in its own slot; heads and USV listen.
    for s in sched.slots:
        if s.beacon == BeaconType.LOC_REPLY:
            node = 1 + 6 * s.cluster + 1 + s.follower
            start[:, node], duration[:, node] = s.start_s, s.airtime_s
    return int(aloha_collisions(start, duration, delay, active=duration > 0).sum())


def test_tdma_guard_for_the_arena_leaves_no_collisions_at_true_distances():
    assert _tdma_collisions(ROOMY) == 0


def test_tdma_with_too_short_a_guard_collides_at_true_distances():
    short = NetworkConfig(schedule=ScheduleConfig(cycle_s=20.0, guard_range_m=20.0))
    assert _tdma_collisions(short) > 0


def test_aloha_start_times_keep_each_packet_inside_the_cycle():
    airtime = torch.full((1000, 6), 0.3)
    start = aloha_start_times(airtime, 4.0, torch.Generator().manual_seed(0))
    assert bool((start >= 0).all()) and bool((start + airtime <= 4.0).all())
    assert start.std().item() > 0.5
