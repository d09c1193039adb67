"""The transmission step of the acoustic network: this step's packets go on the air, their fate
is drawn at every receiver, they are buffered until their reception ends, and the traffic is
counted.

`transmit(net, ...)` is what `AcousticNetwork.exchange` runs; its steps, in order:

    packets_on_air   which slots fire: sender, content, exact length, header timestamp, and the
                     arrival and end of reception at every node (delay d / c)
    packet_fates     shadowing by obstacles, half-duplex (`receiver_busy`), collisions with the
                     band's other packets (`collision_hits`), the channel's draw (sample_delivery,
                     Gilbert-Elliott bursts) and the configured extra loss
    buffer_packets   the packets into the network's reception buffers (samarl.comms.reception)
    account          bits per node, packets delivered and expected at their addressees, the
                     per-link-class tallies

Gathers and scatters go by flat rows of viewed tensors (index_select / index_copy_ on b * S + s
and the like): the same elements as t[fb, fs], at a fraction of the cost.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING

import torch

from samarl.comms import quantize as qz
from samarl.comms.channel import GilbertElliottState, sample_delivery
from samarl.comms.network import NetworkInput
from samarl.comms.packets import (
    _R_VALID,
    GLO_REQUEST,
    LINK_CLASSES,
    LOC_REPLY,
    LOC_REQUEST,
    OVERHEARD,
    REPLY_WIDTH,
    TALLY_COLUMNS,
    TASK_WIDTH,
    take,
)

if TYPE_CHECKING:
    from samarl.comms.acoustic import AcousticNetwork
    from samarl.world.obstacles import Obstacles


@dataclasses.dataclass
class OnAir:
    """This step's K packets, one per fired (world, slot)."""

    fb: torch.Tensor  # [K] world
    fs: torch.Tensor  # [K] slot
    slot_row: torch.Tensor  # [K] (world, slot) in [B * S], distinct
    snd: torch.Tensor  # [K] sender node
    snd_agent: torch.Tensor  # [K] sender as an AUV index (the USV-GC clamped to N - 1)
    key: torch.Tensor  # [K] (world, sender) in [B * R]
    kind: torch.Tensor  # [K] BeaconType code
    cluster: torch.Tensor  # [K] the slot's band
    rx: torch.Tensor  # [K, R, 3] every node's position
    tx: torch.Tensor  # [K, 3] the sender's position
    dist: torch.Tensor  # [K, R] sender to node
    reply: torch.Tensor  # [K, REPLY_WIDTH] the sender's Loc_Reply content
    bits: torch.Tensor  # [K] exact length on the air
    stamp: torch.Tensor  # [K] header timestamp (1 ms)
    arrive: torch.Tensor  # [K, R] start of reception at every node
    done: torch.Tensor  # [K, R] end of reception


@dataclasses.dataclass
class Fates:
    """What became of each packet at each node, [K, R] bool."""

    delivered: torch.Tensor
    listening: torch.Tensor  # the node is alive and not the sender
    blocked: torch.Tensor  # the path is shadowed by an obstacle
    overlapped: torch.Tensor  # another packet overlapped it, or the node was sending (half-duplex)


def transmit(
    net: AcousticNetwork,
    inp: NetworkInput,
    fired: torch.Tensor,
    send_s: torch.Tensor,
    occ: torch.Tensor,
    sender: torch.Tensor,
    active: torch.Tensor,
    pos_all: torch.Tensor,
    alive_all: torch.Tensor,
    reply: torch.Tensor,
    task: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Send this step's packets: draw their fate at every receiver and buffer them.

    fired [B, S] the slots that fire, send_s [B, S] their start, occ [B, S, 3] every slot's start in
    the previous, this and the next cycle, sender / active [B, S] the slots' senders and whether they
    send, pos_all / alive_all [B, R(, 3)] the nodes, reply [B, N, REPLY_WIDTH] and task
    [B, C, P, TASK_WIDTH] the Loc_Reply and Loc_Request contents. Returns bits sent per node [B, R]
    and the packets delivered / expected at their addressees [B].
    """
    packets = packets_on_air(net, fired, send_s, sender, pos_all, reply)
    fates = packet_fates(net, inp, packets, occ, sender, active, pos_all, alive_all)
    buffer_packets(net, packets, fates.delivered, task)
    return account(net, packets, fates)


def target_estimates_carried(inp: NetworkInput) -> torch.Tensor:
    """The heads' fused estimate of every target as the codec delivers it, [B, M, 8]."""
    pos, vel, std, age = qz.quantize_target_estimate(
        inp.head_est_pos, inp.head_est_vel, inp.head_est_std, inp.head_est_age_s
    )
    return torch.cat([pos, vel, std.unsqueeze(-1), age.unsqueeze(-1)], -1)


def packet_contents(net: AcousticNetwork, inp: NetworkInput) -> tuple[torch.Tensor, torch.Tensor]:
    """What every AUV's Loc_Reply [B, N, REPLY_WIDTH] (its AUV_state also that of its
    Loc_Request, when it heads a cluster) and every cluster's Loc_Request [B, C, P, TASK_WIDTH]
    would carry if sent now, quantised as the codec does."""
    B, N = inp.alive.shape
    pos_q, vel_q = qz.quantize_auv_state(inp.pos_est, inp.vel_est)
    z_q = pos_q + qz.quantize_detection_offset(inp.det_rel_pos)  # the receiver's measured target position
    reply = torch.cat(
        [
            pos_q,
            vel_q,
            qz.quantize_instant_reward(inp.instant_reward).unsqueeze(-1),
            inp.error_flags.float().unsqueeze(-1),
            inp.det_valid.float().unsqueeze(-1),
            inp.det_target.float().unsqueeze(-1),
            inp.det_info.flatten(-2),
            z_q,
        ],
        -1,
    )
    C, P = net.n_clusters, net.P
    flat = net.members.flatten()  # [C * P]
    target = inp.head_assignment.index_select(1, flat).clamp(min=0)  # [B, C * P]
    M = net.n_targets
    row = (net._envs * M + target).view(-1)  # (world, target) in [B * M] of every member (B = num_envs)
    est = target_estimates_carried(inp).reshape(B * M, 8).index_select(0, row).view(B, C * P, 8)
    phase = qz.quantize_ring_phase(inp.head_ring_phase).reshape(-1).index_select(0, row).view(B, C * P)
    task = torch.cat(
        [
            target.float().unsqueeze(-1),
            inp.head_ring_slot.index_select(1, flat).float().unsqueeze(-1),
            inp.head_ring_group.index_select(1, flat).float().unsqueeze(-1),
            est,
            phase.unsqueeze(-1),
        ],
        -1,
    )
    return reply, task.view(B, C, P, TASK_WIDTH)


def packets_on_air(
    net: AcousticNetwork,
    fired: torch.Tensor,
    send_s: torch.Tensor,
    sender: torch.Tensor,
    pos_all: torch.Tensor,
    reply: torch.Tensor,
) -> OnAir:
    """The packets of the fired slots: sender, content, length, timestamp, arrival at every node."""
    B, N, R, S = net.num_envs, net.n_agents, net.R, net.S
    fb, fs = fired.nonzero(as_tuple=True)  # [K] the packets of this step
    slot_row = fb * S + fs
    snd = take(sender.reshape(B * S), slot_row)
    snd_agent = snd.clamp(max=N - 1)
    key = fb * R + snd
    kind = take(net.slot_kind, fs)
    rx = take(pos_all, fb)  # [K, R, 3]
    tx = take(pos_all.view(B * R, 3), key)  # [K, 3]
    dist = (rx - tx.unsqueeze(1)).norm(dim=-1)  # [K, R]
    sent_reply = take(reply.view(B * N, REPLY_WIDTH), fb * N + snd_agent)
    with_detection = sent_reply[:, _R_VALID] > 0.5
    bits = torch.where(
        kind == LOC_REPLY,
        torch.where(with_detection, net.reply_bits[1], net.reply_bits[0]),
        take(net.slot_bits, fs).long(),
    )
    airtime = bits.float() / net.channel.bit_rate_bps
    stamp = qz.quantize_timestamp(take(send_s.reshape(B * S), slot_row))
    arrive = stamp.unsqueeze(-1) + dist / net.sound_speed  # delay d / c
    return OnAir(
        fb=fb,
        fs=fs,
        slot_row=slot_row,
        snd=snd,
        snd_agent=snd_agent,
        key=key,
        kind=kind,
        cluster=take(net.slot_cluster, fs),
        rx=rx,
        tx=tx,
        dist=dist,
        reply=sent_reply,
        bits=bits,
        stamp=stamp,
        arrive=arrive,
        done=arrive + airtime.unsqueeze(-1),
    )


def packet_fates(
    net: AcousticNetwork,
    inp: NetworkInput,
    p: OnAir,
    occ: torch.Tensor,
    sender: torch.Tensor,
    active: torch.Tensor,
    pos_all: torch.Tensor,
    alive_all: torch.Tensor,
) -> Fates:
    """Each packet's fate at each node: shadowing, half-duplex, collisions, the channel's draw
    (with its Gilbert-Elliott burst states, written back), the configured extra loss."""
    st, B, R, dev = net.state, net.num_envs, net.R, net.device
    K = p.fb.shape[0]
    blocked = (
        inp.obstacles.select(p.fb).path_blocked(p.tx.unsqueeze(1), p.rx)
        if inp.obstacles is not None
        else torch.zeros(K, R, dtype=torch.bool, device=dev)
    )
    # Half-duplex: the receiver is sending one of its own packets while this one arrives.
    busy = receiver_busy(net, p.fb, occ, p.arrive, p.done)
    # Collisions: another packet of the band (previous, this or next cycle) overlaps at the receiver.
    hits = collision_hits(
        net, inp.obstacles, p.fb, p.fs, p.snd, occ, sender, active, pos_all, p.rx, p.dist, p.arrive, p.done, blocked
    )
    ge_rows = GilbertElliottState(bad=take(st.ge.bad.view(B * R, R), p.key))  # [K, R] the sender's links
    delivered, _, ge_new = sample_delivery(
        p.dist,
        p.bits.unsqueeze(-1),
        net.channel,
        net.generator,
        blocked=blocked,
        receiver_transmitting=busy,
        ge_state=ge_rows,
    )
    listening = take(alive_all, p.fb) & (torch.arange(R, device=dev) != p.snd.unsqueeze(-1))
    delivered = delivered & (hits == 0) & listening
    if net.loss.active:  # the extra loss of network.loss: uniform, and receivers in a deaf spell
        lost = net._loss_draws(K, R) < net.loss.uniform
        if st.deaf is not None:
            lost |= take(st.deaf, p.fb)
        delivered = delivered & ~lost
    # Burst states back, one row per (world, sender): the last of its packets this step.
    order = torch.arange(K, device=dev)
    winner = torch.full((B * R,), -1, dtype=torch.long, device=dev).scatter_reduce(0, p.key, order, "amax")
    last = (take(winner, p.key) == order).nonzero().squeeze(-1)
    st.ge.bad.view(B * R, R).index_copy_(0, take(p.key, last), take(ge_new.bad, last))  # rows distinct
    overlapped = (hits > 0) | (busy & net.channel.half_duplex)
    return Fates(delivered=delivered, listening=listening, blocked=blocked, overlapped=overlapped)


def buffer_packets(net: AcousticNetwork, p: OnAir, delivered: torch.Tensor, task: torch.Tensor) -> None:
    """The packets into the reception buffers, read when their reception ends; a Loc_Request
    carries its cluster's whole Local_task table."""
    st, B, R, S, C, P = net.state, net.num_envs, net.R, net.S, net.n_clusters, net.P
    # The packets' rows (world, slot) are distinct, so index_copy_ writes what t[fb, fs] = v does.
    st.buf_delivered.view(B * S, R).index_copy_(0, p.slot_row, delivered)
    st.buf_complete_s.view(B * S, R).index_copy_(0, p.slot_row, p.done)
    st.buf_send_s.view(B * S).index_copy_(0, p.slot_row, p.stamp)
    st.buf_sender.view(B * S).index_copy_(0, p.slot_row, p.snd)
    st.buf_reply.view(B * S, REPLY_WIDTH).index_copy_(0, p.slot_row, p.reply)
    lk = (p.kind == LOC_REQUEST).nonzero().squeeze(-1)
    task_row = take(p.fb, lk) * C + take(p.cluster, lk)  # (world, cluster) in [B * C]: one Loc_Request slot per band
    task_flat = task.reshape(B * C, P * TASK_WIDTH)
    st.buf_task.view(B * C, P * TASK_WIDTH).index_copy_(0, task_row, take(task_flat, task_row))


def account(net: AcousticNetwork, p: OnAir, f: Fates) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The step's traffic: the addressee of each packet (a Loc_Reply goes to the head its sender
    knows), the followers that overheard a Loc_Reply, the per-link-class tallies and link counts.
    Returns bits sent per node [B, R] and the packets delivered / expected at their addressees [B]."""
    st, B, N, R, C, dev = net.state, net.num_envs, net.n_agents, net.R, net.n_clusters, net.device
    K, kind = p.fb.shape[0], p.kind
    rid = torch.arange(R, device=dev)
    head_k = take(st.head.view(B * C), p.fb * C + p.cluster)
    to_head = torch.where(kind == LOC_REPLY, take(st.known_head.view(B * N), p.fb * N + p.snd_agent), head_k)
    addressee = (
        torch.where(
            (kind == GLO_REQUEST).unsqueeze(-1) | (kind == LOC_REPLY).unsqueeze(-1),
            rid == to_head.unsqueeze(-1),
            torch.where(
                (kind == LOC_REQUEST).unsqueeze(-1), net.node_cluster == p.cluster.unsqueeze(-1), rid == net.usv
            ),
        )
        & f.listening
    )  # [K, R]: live addressees
    got = f.delivered & addressee
    latency = p.done - p.stamp.unsqueeze(-1)
    overheard = f.listening & ~addressee & (rid < N) & (kind == LOC_REPLY).unsqueeze(-1)
    got_over = f.delivered & overheard
    cls = take(net.class_of_kind, kind)
    L = len(LINK_CLASSES)

    def tally_rows(expected: torch.Tensor, got: torch.Tensor, packets: float) -> torch.Tensor:
        return torch.stack(
            [
                torch.full((K,), packets, device=dev),
                expected.sum(-1).float(),
                got.sum(-1).float(),
                (latency * got).sum(-1),
                (f.blocked & expected).sum(-1).float(),
                (f.overlapped & expected).sum(-1).float(),
            ],
            -1,
        )

    rows, rows_over = tally_rows(addressee, got, 1.0), tally_rows(overheard, got_over, 0.0)
    tally = st.tally.view(B * L, len(TALLY_COLUMNS))
    tally.index_put_((p.fb * L + cls,), rows, accumulate=True)
    tally.index_put_((p.fb * L + OVERHEARD,), rows_over, accumulate=True)
    st.link_tries.view(B * R, R).index_put_((p.key,), f.listening.float(), accumulate=True)
    st.link_delivered.view(B * R, R).index_put_((p.key,), f.delivered.float(), accumulate=True)
    bits_step = torch.zeros(B, R, device=dev).index_put_((p.fb, p.snd), p.bits.float(), accumulate=True)
    st.bits_total += bits_step
    delivered_now = torch.zeros(B, device=dev).index_add_(0, p.fb, got.sum(-1).float())
    expected_now = torch.zeros(B, device=dev).index_add_(0, p.fb, addressee.sum(-1).float())
    return bits_step, delivered_now, expected_now


def traffic_totals(net: AcousticNetwork, env_ids: torch.Tensor | None = None) -> dict[str, dict[str, float]]:
    """Totals since the reset over the worlds `env_ids` (default all): per link class the
    packets sent, receptions expected and delivered, the delivery ratio, the mean latency [s],
    the shares of the expected receptions shadowed and overlapped; and the bits per AUV per second."""
    st = net.state if env_ids is None else net.state.select(env_ids)
    tally = st.tally.sum(0)  # [L, TALLY]
    out: dict[str, dict[str, float]] = {}
    for i, name in enumerate(LINK_CLASSES):
        packets, expected, delivered, latency, shadow, overlap = (float(v) for v in tally[i])
        out[name] = {
            "packets": packets,
            "expected": expected,
            "delivered": delivered,
            "delivery_ratio": _share(delivered, expected),
            "latency_s": _share(latency, delivered),
            "shadowed_share": _share(shadow, expected),
            "overlapped_share": _share(overlap, expected),
        }
    elapsed = float(st.last_time_s.clamp(min=net.dt).sum())
    out["all"] = {"bits_per_auv_s": float(st.bits_total[:, : net.n_agents].sum()) / (elapsed * net.n_agents)}
    return out


def _share(part: float, whole: float) -> float:
    return part / whole if whole > 0 else float("nan")


def receiver_busy(net: AcousticNetwork, fb, occ, arrive, done) -> torch.Tensor:
    """[K, R] bool: receiver r sends one of its own packets (previous, this or next cycle) while
    packet k arrives there, own_start < done and arrive < own_end.

    The own intervals are built per world, [B, R, J * 3] (no slot: one ending at -inf). A column
    of that table can only meet a packet where one of its intervals meets [min arrive, max done]
    of its world's packets (the same comparisons), so only those columns are compared packet by
    packet: the same result.
    """
    B = net.num_envs
    own = net._own_slots()  # [B, R, J]
    slot = own.clamp(min=0)
    own_start = occ[net._envs.unsqueeze(-1), slot]  # [B, R, J, 3]
    air = torch.where(own >= 0, net.slot_airtime[slot], -math.inf)
    own_end = (own_start + air.unsqueeze(-1)).flatten(2)  # [B, R, J * 3]
    own_start = own_start.flatten(2)
    first = torch.full((B,), math.inf, device=net.device).scatter_reduce(0, fb, arrive.amin(-1), "amin")
    last = torch.full((B,), -math.inf, device=net.device).scatter_reduce(0, fb, done.amax(-1), "amax")
    live = ((own_start < last.view(B, 1, 1)) & (own_end > first.view(B, 1, 1))).flatten(0, 1).any(0)  # [J * 3]
    cols = live.nonzero().squeeze(-1)
    own_start, own_end = own_start[:, :, cols][fb], own_end[:, :, cols][fb]  # [K, R, live columns]
    return ((own_start < done.unsqueeze(-1)) & (arrive.unsqueeze(-1) < own_end)).any(-1)


def collision_hits(
    net: AcousticNetwork,
    obstacles: Obstacles | None,
    fb,
    fs,
    snd,
    occ,
    sender,
    active,
    pos_all,
    rx,
    dist,
    arrive,
    done,
    blocked,
) -> torch.Tensor:
    """[K, R] float: how many other packets of packet k's band overlap it at receiver r, unshadowed.

    A partner slot p (same band, previous / this / next cycle c) overlaps at r when
    p_arrive < done_r and arrive_r < p_done, with p_arrive = occ + |p_pos - rx_r| / c_sound and
    p_done = p_arrive + airtime_p, its sender active and not r, and occ >= 0. The exact test runs
    only on the (k, p, c) that pass a broad phase on [K, P', 3] which no overlapping triple fails,
    so `hits` is the brute-force result bit for bit:
    - p_arrive >= occ (a distance is >= 0, and float rounding is monotone), so p_arrive < done_r
      needs occ < max_r done;
    - |p_pos - rx_r| <= |p_pos - tx| + |tx - rx_r| (triangle inequality; |p_pos - tx| is
      dist[k, p_snd], the partner's sender being a node too); with 1 m more for the
      rounding of the distances, bound = (occ + reach / c_sound) + airtime_p, computed with the
      same monotone float operations as p_done, is >= p_done at every r, so arrive_r < p_done
      needs min_r arrive < bound.
    Under TDMA most partner slots lie far from the packet in time, so few candidates remain.
    An overlapping packet does not count where its own path to r is shadowed (`obstacles` of
    the worlds, `blocked` [K, R] of this step's packet paths: see `paths_shadowed`).
    """
    K, R = done.shape
    rid = torch.arange(R, device=net.device)
    ps = net.partners[fs]  # [K, P']
    kp = fb.unsqueeze(-1)
    p_snd = sender[kp, ps]
    p_occ = occ[kp, ps]  # [K, P', 3]
    p_air = net.slot_airtime[ps]  # [K, P']
    reach = dist.gather(1, p_snd) + (dist.amax(-1, keepdim=True) + 1.0)  # [K, P']
    bound = (p_occ + (reach / net.sound_speed).unsqueeze(-1)) + p_air.unsqueeze(-1)  # [K, P', 3]
    candidate = (
        (p_occ < done.amax(-1).view(K, 1, 1))
        & (arrive.amin(-1).view(K, 1, 1) < bound)
        & active[kp, ps].unsqueeze(-1)
        & (p_occ >= 0)  # no packets before the mission starts
    )
    ck, cp, cc = candidate.nonzero(as_tuple=True)  # [Q], in the order of the brute-force nonzero
    # The distances as the full [K, P', R] cdist gives them, for the packets with a candidate:
    # the same [P', R] problem per packet (cdist takes its per-pair or, past 25 points a side,
    # its matmul path by those sizes).
    rows, row_of = torch.unique_consecutive(ck, return_inverse=True)
    q_dist = torch.cdist(pos_all[fb[rows].unsqueeze(-1), p_snd[rows]], rx[rows])[row_of, cp]  # [Q, R]
    q_arrive = p_occ[ck, cp, cc].unsqueeze(-1) + q_dist / net.sound_speed
    q_done = q_arrive + p_air[ck, cp].unsqueeze(-1)
    overlap = (q_arrive < done[ck]) & (arrive[ck] < q_done) & (p_snd[ck, cp].unsqueeze(-1) != rid)  # [Q, R]
    qi, qr = overlap.nonzero(as_tuple=True)
    qk, qp = ck[qi], cp[qi]
    if obstacles is not None and qk.numel() > 0:  # (TDMA: mostly no overlap at all)
        quiet = paths_shadowed(net, obstacles, pos_all, fb, snd, blocked, fb[qk], p_snd[qk, qp], qr)
    else:
        quiet = torch.zeros_like(qk, dtype=torch.bool)
    return torch.zeros(K, R, device=net.device).index_put_((qk, qr), (~quiet).float(), accumulate=True)


def paths_shadowed(
    net: AcousticNetwork, obstacles: Obstacles, pos_all, fb, snd, blocked, world, src, dst
) -> torch.Tensor:
    """Whether the paths src -> dst (nodes, in worlds `world`, [Q] each) are shadowed, [Q] bool.

    A path's fate depends only on its world and its two end nodes, and `Obstacles.path_blocked`
    decides each path on its own, whatever it is batched with; so the paths this step's packets (fb, snd -> r)
    already took are read from their `blocked` [K, R], and each other distinct path is tested once.
    """
    B, R, dev = net.num_envs, net.R, net.device
    K = fb.shape[0]
    # Path (world, src, dst) -> its row in cat([blocked, fresh]), -1 while unknown; where two
    # packets took one path, either row holds the same answer.
    table = torch.full((B * R * R,), -1, dtype=torch.long, device=dev)
    table[((fb * R + snd) * R).unsqueeze(-1) + torch.arange(R, device=dev)] = torch.arange(K * R, device=dev).view(K, R)
    key = (world * R + src) * R + dst
    need = torch.zeros(B * R * R, dtype=torch.bool, device=dev)
    need[key[table[key] < 0]] = True
    new = need.nonzero().squeeze(-1)  # [U] the other distinct paths
    w, i, j = new // (R * R), new // R % R, new % R
    fresh = obstacles.select(w).path_blocked(pos_all[w, i].unsqueeze(1), pos_all[w, j].unsqueeze(1)).squeeze(1)
    table[new] = torch.arange(K * R, K * R + new.shape[0], device=dev)
    return torch.cat([blocked.flatten(), fresh])[table[key]]
