"""The clusters' frequency bands (FDMA) and the TDMA slot table of each band, checked to fit the
beacon cycle."""

from __future__ import annotations

import math

import torch

from samarl.comms.channel import sound_speed_m_s
from samarl.comms.config import ChannelConfig, NetworkConfig
from samarl.comms.network import cluster_of_agents, cluster_of_targets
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
