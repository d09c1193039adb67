"""The clusters' frequency bands (FDMA) and the TDMA slot table of each band, checked to fit the
beacon cycle; the offered load of that cycle against the modem's capacity (`traffic_budget`)."""

from __future__ import annotations

import math

import torch

from samarl.comms.beacons import BeaconType, bit_length
from samarl.comms.channel import sound_speed_m_s
from samarl.comms.config import ChannelConfig, NetworkConfig
from samarl.comms.network import cluster_of_agents, cluster_of_targets, naive_broadcast_bits
from samarl.comms.schedule import Schedule, ScheduleError, build_schedule


def band_channel(cfg: NetworkConfig, n_clusters: int) -> ChannelConfig:
    """One cluster's sub-band: 1/C of the modem's band and of its bit rate, at the modem's carrier.

    Transmit power stays that of the modem, so Eb/N0 = SNR * B / R keeps the ratio B / R while the
    band noise falls with the band: narrower bands lose fewer packets to noise, and pay in airtime.
    """
    ch = cfg.channel
    return ch.model_copy(
        update={"bandwidth_khz": ch.bandwidth_khz / n_clusters, "bit_rate_bps": ch.bit_rate_bps / n_clusters}
    )


def arena_reach_m(arena_size_m: float, depth_m: float) -> float:
    """Longest path between two nodes in the arena box: its 3-D diagonal sqrt(2 L^2 + H^2)."""
    return math.sqrt(2.0 * arena_size_m**2 + depth_m**2)


def band_schedules(
    cfg: NetworkConfig, n_agents: int, n_targets: int, arena_size_m: float, depth_m: float, dt_s: float
) -> tuple[NetworkConfig, list[Schedule]]:
    """The per-cluster band configuration and the TDMA slot table of every cluster's band.

    Raises ScheduleError with the numbers when a band's cycle does not fit `schedule.cycle_s`, or
    when a packet could still be on its way when its slot comes round again (the longest airtime
    plus the arena's longest delay plus one policy step must fit in a cycle).
    """
    cluster = cluster_of_agents(n_agents, cfg)
    n_clusters = int(cluster.max()) + 1
    sizes = torch.bincount(cluster, minlength=n_clusters).tolist()
    targets = torch.bincount(cluster_of_targets(n_targets, n_clusters), minlength=n_clusters).tolist()
    channel = band_channel(cfg, n_clusters)
    band = cfg.model_copy(update={"channel": channel})
    where = (
        f"{n_clusters} cluster bands of {channel.bandwidth_khz:g} kHz at {channel.bit_rate_bps:g} bit/s each"
        if n_clusters > 1
        else "one cluster on the whole band"
    )
    schedules = []
    for c in range(n_clusters):
        try:
            schedules.append(build_schedule(1, [sizes[c]], [targets[c]], arena_size_m, depth_m, band))
        except ScheduleError as exc:
            raise ScheduleError(f"cluster {c} ({sizes[c]} AUVs, {targets[c]} targets; {where}): {exc}") from None
    reach_s = arena_reach_m(arena_size_m, depth_m) / sound_speed_m_s(channel)
    longest = max(s.airtime_s for sched in schedules for s in sched.slots)
    if longest + reach_s + dt_s > cfg.schedule.cycle_s + 1e-9:
        raise ScheduleError(
            f"schedule.cycle_s={cfg.schedule.cycle_s:g} s is too short for the packets to arrive before their slot "
            f"comes round again: longest airtime {longest:.3f} s + longest delay {reach_s:.3f} s + policy step "
            f"{dt_s:g} s = {longest + reach_s + dt_s:.3f} s ({where})"
        )
    return band, schedules


def traffic_budget(
    cfg: NetworkConfig, n_agents: int, n_targets: int, arena_size_m: float, depth_m: float, dt_s: float
) -> dict[str, float]:
    """Offered load of the beacon cycle against the modem's capacity and a naive all-to-all broadcast.

    Beacons: every slot of every band's cycle once per `cycle_s` (Loc_Replies with a detection,
    their longest form). Naive (`naive_broadcast_bits`, every AUV alive and with a detection):
    each AUV sends its full state and detection (a Loc_Reply with a detection) to every other AUV,
    one addressed packet each, every cycle, over the whole band; its shortest TDMA cycle holds
    N (N - 1) such slots with the same guard.
    """
    band, schedules = band_schedules(cfg, n_agents, n_targets, arena_size_m, depth_m, dt_s)
    cycle = cfg.schedule.cycle_s
    capacity = cfg.channel.bit_rate_bps
    beacon_bits = sum(s.bits for sched in schedules for s in sched.slots)
    auv_bits = sum(s.bits for sched in schedules for s in sched.slots if s.sender_role != "usv")
    reply_bits = bit_length(BeaconType.LOC_REPLY, has_detection=1)
    everyone = torch.ones(1, n_agents, dtype=torch.bool)
    naive_bits = float(naive_broadcast_bits(everyone, everyone, cycle, cycle))  # one cycle's packets
    guard_s = schedules[0].guard_s
    return {
        "capacity_bps": capacity,
        "cycle_s": cycle,
        "beacon_bits_per_cycle": float(beacon_bits),
        "beacon_load_bps": beacon_bits / cycle,
        "beacon_bits_per_auv_s": auv_bits / cycle / n_agents,
        "beacon_share_of_capacity": beacon_bits / cycle / capacity,
        "naive_bits_per_cycle": float(naive_bits),
        "naive_load_bps": naive_bits / cycle,
        "naive_bits_per_auv_s": naive_bits / cycle / n_agents,
        "naive_share_of_capacity": naive_bits / cycle / capacity,
        "naive_cycle_s": n_agents * (n_agents - 1) * (reply_bits / capacity + guard_s),
    }
