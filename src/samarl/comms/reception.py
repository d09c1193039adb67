"""The reception step of the acoustic network, fast: the protocol's steps of the readable
reference (`samarl.comms.reference`) on the packets with a due reception only.

`receive(net, t, advance)` is what `AcousticNetwork._receive` runs; the functions below it are
its steps, in the order they write the network's state.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING

import torch

from samarl.comms.packets import (
    _R_INFO,
    _R_POS,
    _R_TARGET,
    _R_VALID,
    _R_VEL,
    _R_Z,
    _T_EST,
    _T_GROUP,
    _T_PHASE,
    _T_SLOT,
    _T_TARGET,
    LOC_REPLY,
    LOC_REQUEST,
    REPLY_WIDTH,
    TASK_WIDTH,
    take,
)
from samarl.world.tensorops import as_float, gt, le

if TYPE_CHECKING:
    from samarl.comms.acoustic import AcousticNetwork


@dataclasses.dataclass
class DuePackets:
    """The packets (world, slot) of this step with a due reception, in ascending b * S + s order."""

    due: torch.Tensor  # [B * S, R] 0/1: reception of packet (b, s) at receiver r ends in this step
    packet: torch.Tensor  # [P] long: b * S + s
    slot: torch.Tensor  # [P] long
    world: torch.Tensor  # [P] long
    kind: torch.Tensor  # [P] BeaconType code
    sender: torch.Tensor  # [P] long
    sent_at: torch.Tensor  # [P] time stamp
    cluster_row: torch.Tensor  # [P] long: (world, cluster of the slot) in [B * C]
    n_agents: int

    def receptions(
        self, chosen: torch.Tensor, mask: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The due receptions among the AUVs (times `mask` [len(chosen), N]) of the packets `chosen`
        (indices into `packet`), in (world, slot, receiver) order: (index into `packet`, index into
        `chosen`, receiving AUV) for each."""
        rows = self.due[:, : self.n_agents].index_select(0, self.packet.index_select(0, chosen))
        local, auv = (rows if mask is None else rows.mul_(mask)).nonzero(as_tuple=True)
        return chosen.index_select(0, local), local, auv


def receive(net: AcousticNetwork, t: torch.Tensor, advance: torch.Tensor):
    """Apply the packets whose reception ends in this step. Returns topology [B, N, N],
    reception [B, N] and the received information on every AUV's target ([B, N, 3, 3], [B, N, 3], [B, N]).

    The protocol's steps are those of the readable reference, `samarl.comms.reference`
    (Local_task, neighbour tables, detections, what the step heard); this is its fast form.
    It works on the packets (world, slot) with a due reception: each group of receptions
    (Loc_Request to its cluster, Loc_Reply / Loc_Request to the AUVs, ...) is a `nonzero` of its
    packets' due rows, the same receptions in the same (world, slot, receiver) order as the
    whole [B, S, R] table's, and a packet's content and weights are computed once, with the same
    float operations. So every write (last one wins) and every sum (in index order, from 0) is
    that of a pass over all receptions; receptions left out of a sum add exact zeros (0 * a
    finite value; a packet with a non-finite one keeps them all). tests/comms/test_acoustic_receive.py
    checks the two against each other bit for bit.
    """
    due = due_packets(net, t, advance)
    take_local_tasks(net, due, t)
    heard_pairs = update_neighbour_tables(net, due)
    info, vec, used = fuse_detections(net, due)
    return decoded_links(net, due, heard_pairs), head_receptions(net, due), info, vec, used


def due_packets(net: AcousticNetwork, t: torch.Tensor, advance: torch.Tensor) -> DuePackets:
    st, B, S = net.state, net.num_envs, net.S
    ends = st.buf_complete_s
    after = torch.where(advance, t - net.dt, math.inf).view(B, 1, 1)  # a world that does not advance: none due
    due = gt(ends, after).mul_(le(ends, t.view(B, 1, 1))).mul_(as_float(st.buf_delivered)).view(B * S, net.R)
    packet = due.sum(-1).nonzero().squeeze(-1)  # [P] packets b * S + s with a due reception, ascending
    slot, world = packet % S, packet // S
    return DuePackets(
        due=due,
        packet=packet,
        slot=slot,
        world=world,
        kind=net.slot_kind.index_select(0, slot),
        sender=st.buf_sender.view(B * S).index_select(0, packet),
        sent_at=st.buf_send_s.view(B * S).index_select(0, packet),
        cluster_row=world * net.n_clusters + net.slot_cluster.index_select(0, slot),
        n_agents=net.n_agents,
    )


def take_local_tasks(net: AcousticNetwork, due: DuePackets, t: torch.Tensor) -> None:
    """Loc_Request: its cluster's members take their Local_task and learn who the head is."""
    st, B, N, C = net.state, net.num_envs, net.n_agents, net.n_clusters
    requests = (due.kind == LOC_REQUEST).nonzero().squeeze(-1)
    members_of_its_cluster = take(net._cluster_member, take(net.slot_cluster, take(due.slot, requests)))
    pkt, _, auv = due.receptions(requests, members_of_its_cluster)
    task = take(
        st.buf_task.view(B * C * net.P, TASK_WIDTH),
        take(due.cluster_row, pkt) * net.P + take(net.member_index, auv),
    )
    world = take(due.world, pkt)
    row = world * N + auv  # distinct: an AUV hears one Loc_Request slot of its cluster
    sent_at = take(due.sent_at, pkt)
    st.task_target.view(B * N).scatter_(0, row, task[:, _T_TARGET].long())
    st.task_slot.view(B * N).scatter_(0, row, task[:, _T_SLOT].long())
    st.task_group.view(B * N).scatter_(0, row, task[:, _T_GROUP].long())
    st.task_phase.view(B * N).scatter_(0, row, task[:, _T_PHASE])
    estimate = task[:, _T_EST].clone()
    estimate[:, 7] = estimate[:, 7] + (take(t, world) - sent_at)  # the estimate aged on its way
    st.task_est.view(B * N, 8).index_copy_(0, row, estimate)
    sender = take(due.sender, pkt)
    st.known_head.view(B * N).scatter_(0, row, sender)
    from_head = sender == take(st.head.view(B * C), take(due.cluster_row, pkt))
    heard = st.head_heard_s.view(B * N)
    heard.scatter_(0, row, torch.where(from_head, sent_at, take(heard, row)))


def update_neighbour_tables(net: AcousticNetwork, due: DuePackets) -> torch.Tensor:
    """Loc_Reply, and Loc_Request with the head's own AUV_state: every AUV that decoded one
    updates its neighbour table. Returns the (world, receiver, sender) rows written, in [B * N * N]."""
    st, B, N, S = net.state, net.num_envs, net.n_agents, net.S
    with_state = ((due.kind == LOC_REQUEST) | (due.kind == LOC_REPLY)).nonzero().squeeze(-1)
    _, local, auv = due.receptions(with_state)
    sent = take(st.buf_reply.view(B * S, REPLY_WIDTH), take(due.packet, with_state))  # [P_s, REPLY_WIDTH]
    receiver_0 = take(due.world * (N * N) + due.sender, with_state)  # (world, receiver 0, sender)
    pair = take(receiver_0, local) + auv * N  # [m] (world, receiver, sender)
    pair3 = pair.unsqueeze(-1).expand(-1, 3)
    # scatter_ writes each column in index order (the last write of a repeated row wins)
    st.nb_pos.view(B * N * N, 3).scatter_(0, pair3, take(sent[:, _R_POS].contiguous(), local))
    st.nb_vel.view(B * N * N, 3).scatter_(0, pair3, take(sent[:, _R_VEL].contiguous(), local))
    st.nb_stamp_s.view(B * N * N).scatter_(0, pair, take(take(due.sent_at, with_state), local))
    st.nb_known.view(B * N * N).index_fill_(0, pair, True)
    return pair


def fuse_detections(net: AcousticNetwork, due: DuePackets) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Loc_Reply: the sender's detection, fused where it is of the receiver's target, and kept
    as the receiver's latest fix of that target. Content and weights once per packet."""
    st, B, N, M, S, dev = net.state, net.num_envs, net.n_agents, net.n_targets, net.S, net.device
    replies = (due.kind == LOC_REPLY).nonzero().squeeze(-1)
    content = take(st.buf_reply.view(B * S, REPLY_WIDTH), take(due.packet, replies))  # [P_r, REPLY_WIDTH]
    detected = content[:, _R_VALID] > 0.5
    target = content[:, _R_TARGET].long()
    information = content[:, _R_INFO].unflatten(-1, (3, 3))
    position = content[:, _R_Z]
    information_vector = (information @ position.unsqueeze(-1)).squeeze(-1)
    weight = detected.float() * torch.diagonal(information, dim1=-2, dim2=-1).sum(-1) / 3.0
    weighted_position = weight.unsqueeze(-1) * position
    stamp = torch.where(detected, take(due.sent_at, replies), -math.inf)
    # Without a detection, a packet adds 0 * (finite value) everywhere, unless a value is not
    # finite (then so is their sum; a sum that overflows only keeps a few more).
    odd = ~torch.isfinite(
        content[:, _R_INFO].sum(-1) + information_vector.sum(-1) + weight + weighted_position.sum(-1)
    )  # [P_r]
    kept = (detected | odd).nonzero().squeeze(-1)
    _, local, auv = due.receptions(take(replies, kept))
    reply = take(kept, local)  # row in content
    row = take(due.world, take(replies, reply)) * N + auv
    detected_r, target_r = take(detected, reply), take(target, reply)
    # Information-form fusion of independent measurements (Bar-Shalom et al. 2001, ch. 7).
    of_own_target = detected_r & (target_r == take(st.task_target.view(B * N), row))
    summed = (of_own_target | take(odd, reply)).nonzero().squeeze(-1)
    row_s, reply_s, use = take(row, summed), take(reply, summed), take(of_own_target, summed).float()
    info = torch.zeros(B * N, 3, 3, device=dev)
    info.index_put_((row_s,), take(information, reply_s) * use[:, None, None], accumulate=True)
    vec = torch.zeros(B * N, 3, device=dev)
    vec.index_put_((row_s,), take(information_vector, reply_s) * use[:, None], accumulate=True)
    used = torch.zeros(B * N, dtype=torch.bool, device=dev)
    used.index_fill_(0, take(row_s, use.nonzero().squeeze(-1)), True)  # = count of detections used > 0
    # Latest fix of each target: inverse-variance mean of the detections decoded in this step.
    key = row * M + target_r
    weight_sum = torch.zeros(B * N * M, device=dev).index_add_(0, key, take(weight, reply))
    position_sum = torch.zeros(B * N * M, 3, device=dev)
    weighted = take(weighted_position, reply)
    for c in range(3):  # a column's sum is that of the [.., 3] index_add_: in index order
        position_sum[:, c].index_add_(0, key, weighted[:, c])
    newest = torch.full((B * N * M,), -math.inf, device=dev).scatter_reduce(0, key, take(stamp, reply), "amax")
    fixed = (weight_sum > 0).nonzero().squeeze(-1)  # the (world, AUV, target) with a new fix
    total = take(weight_sum, fixed).clamp(min=1e-12)
    st.fix_pos.view(B * N * M, 3).index_copy_(0, fixed, take(position_sum, fixed) / total.unsqueeze(-1))
    st.fix_var.view(B * N * M).scatter_(0, fixed, 1.0 / total)
    st.fix_stamp_s.view(B * N * M).scatter_(0, fixed, take(newest, fixed))
    return info.view(B, N, 3, 3), vec.view(B, N, 3), used.view(B, N)


def head_receptions(net: AcousticNetwork, due: DuePackets) -> torch.Tensor:
    """[B, N] bool: the head of AUV i's cluster decoded its Loc_Reply in this step."""
    st, B, N, C = net.state, net.num_envs, net.n_agents, net.n_clusters
    replies = (due.kind == LOC_REPLY).nonzero().squeeze(-1)
    head = take(st.head.view(B * C), take(due.cluster_row, replies))  # [P_r] head of the packet's cluster (-1: none)
    heard_by_head = take(due.due.view(-1), take(due.packet, replies) * net.R + head.clamp(min=0)) * as_float(head >= 0)
    at_head = take(replies, heard_by_head.nonzero().squeeze(-1))
    reception = torch.zeros(B * N, dtype=torch.bool, device=net.device)
    reception.index_fill_(0, take(due.world, at_head) * N + take(due.sender, at_head), True)
    return reception.view(B, N)


def decoded_links(net: AcousticNetwork, due: DuePackets, heard_pairs: torch.Tensor) -> torch.Tensor:
    """[B, N, N] bool: AUV i decoded a packet of AUV j in this step (and every AUV itself);
    `heard_pairs` are the Loc_Request / Loc_Reply links, already found by the neighbour tables."""
    B, N = net.num_envs, net.n_agents
    others = ((due.sender < N) & ~((due.kind == LOC_REQUEST) | (due.kind == LOC_REPLY))).nonzero().squeeze(-1)
    pkt, _, auv = due.receptions(others)  # the AUVs' other packets
    topology = net._eye_flat.repeat(B).index_fill_(0, heard_pairs, True)
    topology.index_fill_(0, (take(due.world, pkt) * N + auv) * N + take(due.sender, pkt), True)
    return topology.view(B, N, N)
