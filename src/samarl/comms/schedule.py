"""Medium access for the beacons: the TDMA beacon cycle of docs/communication.md and the ALOHA alternative.

TDMA: one cycle (default 4 s) is ``Glo_Request`` to each cluster head, ``Loc_Request`` of each head,
one ``Loc_Reply`` slot per follower, ``Glo_Reply`` of each head. A slot lasts the beacon's
airtime (its exact bit count from the codec over the bit rate) plus a guard equal to the longest
propagation delay, so the packet has reached every node before the next slot opens: a slot
boundary between senders A and B is safe at every receiver when the guard covers d(A, B) / c
(triangle inequality), and the arena's diagonal bounds d(A, B).

ALOHA: every node sends when it likes; `aloha_collisions` finds the receptions that overlap in
time at a receiver (or that a half-duplex receiver missed while sending). It takes any transmit
times, so it also shows what a TDMA table with too short a guard does at the actual distances.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, Sequence

import torch

from samarl.comms.beacons import PAPER_NAMES, BeaconType, bit_length
from samarl.comms.channel import sound_speed_m_s
from samarl.comms.config import NetworkConfig

SenderRole = Literal["usv", "head", "follower"]


class ScheduleError(ValueError):
    """A beacon cycle that cannot be built; the message gives the needed and the available time."""


@dataclass(frozen=True)
class Slot:
    """One transmission of the cycle. `follower` is the 0-based follower index within `cluster` (None for usv/head)."""

    start_s: float
    airtime_s: float
    guard_s: float
    beacon: BeaconType
    sender_role: SenderRole
    cluster: int
    follower: int | None
    bits: int

    @property
    def duration_s(self) -> float:
        return self.airtime_s + self.guard_s

    @property
    def end_s(self) -> float:
        return self.start_s + self.duration_s


@dataclass(frozen=True)
class Schedule:
    """The slot table of one TDMA cycle."""

    cycle_s: float
    guard_s: float
    guard_range_m: float
    sound_speed_m_s: float
    slots: tuple[Slot, ...]

    @property
    def used_s(self) -> float:
        return self.slots[-1].end_s if self.slots else 0.0

    @property
    def idle_s(self) -> float:
        return self.cycle_s - self.used_s

    def markdown(self) -> str:
        """The slot table as markdown (docs/communication.md)."""
        lines = [
            "| slot | start [s] | beacon | sender | bits | airtime [s] | guard [s] | end [s] |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for k, s in enumerate(self.slots):
            sender = {"usv": f"USV-GC -> head {s.cluster}", "head": f"head {s.cluster}"}.get(
                s.sender_role, f"follower {s.follower} of cluster {s.cluster}"
            )
            lines.append(
                f"| {k} | {s.start_s:.3f} | {PAPER_NAMES[s.beacon]} | {sender} | {s.bits} | "
                f"{s.airtime_s:.3f} | {s.guard_s:.3f} | {s.end_s:.3f} |"
            )
        lines.append(
            f"\nCycle {self.cycle_s:g} s: {self.used_s:.3f} s used, {self.idle_s:.3f} s idle; guard "
            f"{self.guard_s:.3f} s = {self.guard_range_m:.0f} m / {self.sound_speed_m_s:.1f} m/s."
        )
        return "\n".join(lines) + "\n"


def guard_range_m(arena_size_m: float, depth_m: float, cfg: NetworkConfig) -> float:
    """Distance the guard covers: configured, or the 3-D diagonal of the arena box sqrt(2 L^2 + H^2)."""
    if cfg.schedule.guard_range_m is not None:
        return cfg.schedule.guard_range_m
    return math.sqrt(2.0 * arena_size_m**2 + depth_m**2)


def _slot_table(
    n_clusters: int,
    cluster_sizes: Sequence[int],
    n_targets_per_cluster: Sequence[int] | int,
    arena_size_m: float,
    depth_m: float,
    cfg: NetworkConfig,
) -> tuple[list[Slot], float, float, float]:
    """Slots back to back from t = 0, with (guard_s, guard range [m], c [m/s])."""
    sizes = [int(s) for s in cluster_sizes]
    if isinstance(n_targets_per_cluster, int):
        targets = [n_targets_per_cluster] * n_clusters
    else:
        targets = [int(t) for t in n_targets_per_cluster]
    if n_clusters < 1 or len(sizes) != n_clusters or len(targets) != n_clusters:
        raise ScheduleError(
            f"n_clusters={n_clusters} needs that many cluster_sizes ({len(sizes)} given) and "
            f"n_targets_per_cluster ({len(targets)} given)"
        )
    for c, (size, n_t) in enumerate(zip(sizes, targets)):
        if size < 1 or n_t < 0:
            raise ScheduleError(f"cluster {c}: size {size} must be >= 1 and its target count {n_t} >= 0")
        if size - 1 > cfg.schedule.loc_reply_slots:
            raise ScheduleError(
                f"cluster {c} has {size - 1} followers but schedule.loc_reply_slots={cfg.schedule.loc_reply_slots}"
            )
    c_m_s = sound_speed_m_s(cfg.channel)
    reach_m = guard_range_m(arena_size_m, depth_m, cfg)
    guard_s = reach_m / c_m_s
    rate = cfg.channel.bit_rate_bps

    plan: list[tuple[BeaconType, SenderRole, int, int | None, int]] = []
    for c in range(n_clusters):
        plan.append((BeaconType.GLO_REQUEST, "usv", c, None, bit_length(BeaconType.GLO_REQUEST, n_targets=targets[c])))
    for c in range(n_clusters):
        bits = bit_length(BeaconType.LOC_REQUEST, n_tasks=sizes[c], n_estimates=targets[c])
        plan.append((BeaconType.LOC_REQUEST, "head", c, None, bits))
    reply_bits = bit_length(BeaconType.LOC_REPLY, has_detection=1)
    for c in range(n_clusters):
        for f in range(sizes[c] - 1):
            plan.append((BeaconType.LOC_REPLY, "follower", c, f, reply_bits))
    for c in range(n_clusters):
        bits = bit_length(BeaconType.GLO_REPLY, n_members=sizes[c], n_progress=targets[c])
        plan.append((BeaconType.GLO_REPLY, "head", c, None, bits))

    slots, t = [], 0.0
    for beacon, role, c, f, bits in plan:
        slots.append(Slot(t, bits / rate, guard_s, beacon, role, c, f, bits))
        t += bits / rate + guard_s
    return slots, guard_s, reach_m, c_m_s


def required_cycle_s(
    n_clusters: int,
    cluster_sizes: Sequence[int],
    n_targets_per_cluster: Sequence[int] | int,
    arena_size_m: float,
    depth_m: float,
    cfg: NetworkConfig,
) -> float:
    """Shortest beacon cycle [s] that holds every slot of `build_schedule` (same arguments)."""
    slots, *_ = _slot_table(n_clusters, cluster_sizes, n_targets_per_cluster, arena_size_m, depth_m, cfg)
    return slots[-1].end_s


def build_schedule(
    n_clusters: int,
    cluster_sizes: Sequence[int],
    n_targets_per_cluster: Sequence[int] | int,
    arena_size_m: float,
    depth_m: float,
    cfg: NetworkConfig,
) -> Schedule:
    """The TDMA slot table of one beacon cycle; ScheduleError (with the numbers) if it does not fit.

    cluster_sizes[c] counts cluster c's members, head included; n_targets_per_cluster[c] the
    targets it is given (one int: the same for all); depth_m the deepest seafloor. Loc_Reply is
    charged with a detection (its longest form), Loc_Request with one task per member and one
    estimate per target.
    """
    slots, guard_s, reach_m, c_m_s = _slot_table(
        n_clusters, cluster_sizes, n_targets_per_cluster, arena_size_m, depth_m, cfg
    )
    needed = slots[-1].end_s
    cycle = cfg.schedule.cycle_s
    if needed > cycle + 1e-9:
        airtimes: dict[str, set[str]] = {}
        for s in slots:
            airtimes.setdefault(PAPER_NAMES[s.beacon], set()).add(f"{s.airtime_s:.3f} s ({s.bits} bits)")
        detail = "; ".join(f"{name} {', '.join(sorted(v))}" for name, v in airtimes.items())
        rate = cfg.channel.bit_rate_bps
        raise ScheduleError(
            f"beacon cycle needs {needed:.3f} s but schedule.cycle_s={cycle:g} s: {len(slots)} slots, airtime "
            f"{sum(s.airtime_s for s in slots):.3f} s in all at {rate:g} bit/s ({detail}), plus a guard of "
            f"{guard_s:.3f} s per slot ({reach_m:.0f} m / {c_m_s:.1f} m/s, {len(slots) * guard_s:.3f} s in all). "
            f"Raise schedule.cycle_s to at least {needed:.3f}, raise channel.bit_rate_bps, or set "
            "schedule.guard_range_m to the longest link that must stay collision-free"
        )
    return Schedule(cycle, guard_s, reach_m, c_m_s, tuple(slots))


def aloha_start_times(airtime_s: torch.Tensor, cycle_s: float, generator: torch.Generator) -> torch.Tensor:
    """Pure ALOHA within a cycle: each node starts uniformly in [0, cycle_s - airtime]. airtime_s: [..., N]."""
    if bool((airtime_s > cycle_s).any()):
        raise ScheduleError(f"an airtime of {float(airtime_s.max()):.3f} s does not fit a cycle of {cycle_s:g} s")
    # Drawn on the generator's device, then moved: one seed, the same times on any device.
    u = torch.rand(airtime_s.shape, generator=generator, device=generator.device, dtype=airtime_s.dtype)
    return u.to(airtime_s.device) * (cycle_s - airtime_s)


def aloha_collisions(
    tx_start_s: torch.Tensor,
    tx_duration_s: torch.Tensor,
    delay_s: torch.Tensor,
    active: torch.Tensor | None = None,
    interferes: torch.Tensor | None = None,
    half_duplex: bool = True,
) -> torch.Tensor:
    """Receptions destroyed by overlap: lost [..., N_tx, N_rx] bool.

    tx_start_s, tx_duration_s: [..., N] per node; delay_s: [..., N_tx, N_rx] propagation delay;
    active: [..., N] bool, the node sends in this window (default all); interferes: [..., N_tx, N_rx]
    bool, whether the sender's signal reaches the receiver strongly enough to corrupt another
    packet (default all; pass ~blocked to let shadowed paths not interfere). Packet j at receiver i
    arrives over [s_j + tau_ji, s_j + tau_ji + T_j]; it is lost if another active, interfering
    packet's arrival interval at i overlaps it (no capture: both are lost), or, half-duplex, if i
    itself transmits during it. The diagonal (a node and itself) is False.
    """
    n = tx_start_s.shape[-1]
    if active is None:
        active = torch.ones_like(tx_start_s, dtype=torch.bool)
    eye = torch.eye(n, dtype=torch.bool, device=tx_start_s.device)
    arrive = tx_start_s.unsqueeze(-1) + delay_s  # [..., j, i]
    leave = arrive + tx_duration_s.unsqueeze(-1)  # [..., j, i]
    # Every pair (packet j, packet k) at receiver i: [..., j, k, i]
    a_j, l_j = arrive.unsqueeze(-2), leave.unsqueeze(-2)
    a_k, l_k = arrive.unsqueeze(-3), leave.unsqueeze(-3)
    overlap = (a_k < l_j) & (a_j < l_k)
    heard = active.unsqueeze(-1)  # [..., k, 1]: k sends at all
    if interferes is not None:
        heard = heard & interferes  # [..., k, i]
    others = ~eye.view(n, n, 1) & ~eye.view(1, n, n)  # k != j and k != i
    lost = (overlap & heard.unsqueeze(-3) & others).any(dim=-2)  # [..., j, i]
    if half_duplex:
        own_start = tx_start_s.unsqueeze(-2)  # [..., 1, i]
        own_end = own_start + tx_duration_s.unsqueeze(-2)
        lost = lost | ((own_start < leave) & (arrive < own_end) & active.unsqueeze(-2))
    return lost & active.unsqueeze(-1) & ~eye
