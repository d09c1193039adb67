"""The reception step of the acoustic network, written for reading: the reference that
`AcousticNetwork._receive` optimises.

At the end of a policy step every packet whose reception ended within the step, at a receiver
that decoded it, is applied, in the protocol's four steps:

1. **Local_task** (`take_local_tasks`): each AUV that decoded its own cluster's Loc_Request takes
   its task (target, ring slot, group size, ring phase, the head's estimate of the target, aged by
   the packet's flight) and learns who sent it, the head it now knows;
2. **neighbour tables** (`update_neighbour_tables`): each AUV that decoded a Loc_Reply, or a
   Loc_Request (which carries the head's own AUV_state), records the sender's position, velocity
   and time stamp;
3. **detections** (`fuse_detections`): the detections in the decoded Loc_Replies, fused in
   information form where they are of the receiver's own target (Bar-Shalom et al. 2001, ch. 7),
   and each target's latest fix, the inverse-variance mean of the detections decoded this step;
4. **what the step heard** (`head_receptions`, `decoded_links`): whether the head of an AUV's
   cluster decoded its Loc_Reply (the trainer's `reception`), and who decoded a packet of whom
   (the topology, every AUV hearing itself).

It works on the whole table of due receptions [B, S, R] (world, beacon slot, receiver) with one
`nonzero`, and so costs memory in proportion to B x S x R; the fast path visits only the packets
with a due reception. Both write every field in the same order and sum in the same order, and
tests/comms/test_acoustic_receive.py checks that they give the same results bit for bit.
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
)

if TYPE_CHECKING:
    from samarl.comms.acoustic import AcousticNetwork


@dataclasses.dataclass
class DueReceptions:
    """Every reception applied in this step, one entry each, in (world, slot, receiver) order."""

    world: torch.Tensor  # [D] long
    slot: torch.Tensor  # [D] long: the beacon slot of the packet
    receiver: torch.Tensor  # [D] long: an AUV (< N) or the USV (N)
    kind: torch.Tensor  # [D] the packet's BeaconType code
    sender: torch.Tensor  # [D] long
    sent_at: torch.Tensor  # [D] the packet's time stamp
    cluster: torch.Tensor  # [D] long: the cluster of the packet's slot

    def where(self, mask: torch.Tensor) -> DueReceptions:
        index = mask.nonzero(as_tuple=True)[0]
        return DueReceptions(*(getattr(self, f.name)[index] for f in dataclasses.fields(self)))


def due_receptions(net: AcousticNetwork, t: torch.Tensor, advance: torch.Tensor) -> DueReceptions:
    """The receptions that end in the step (t - dt, t] of the worlds that advance, at receivers
    that decoded the packet."""
    st, B = net.state, net.num_envs
    ends = st.buf_complete_s
    in_step = (ends > (t - net.dt).view(B, 1, 1)) & (ends <= t.view(B, 1, 1))
    world, slot, receiver = (st.buf_delivered & in_step & advance.view(B, 1, 1)).nonzero(as_tuple=True)
    return DueReceptions(
        world=world,
        slot=slot,
        receiver=receiver,
        kind=net.slot_kind[slot],
        sender=st.buf_sender[world, slot],
        sent_at=st.buf_send_s[world, slot],
        cluster=net.slot_cluster[slot],
    )


def take_local_tasks(net: AcousticNetwork, rx: DueReceptions, t: torch.Tensor) -> None:
    """Step 1: the members of the Loc_Request's cluster take their task and learn their head."""
    st, N = net.state, net.n_agents
    mine = (rx.kind == LOC_REQUEST) & (rx.receiver < N)
    mine &= net.node_cluster[rx.receiver] == rx.cluster  # node_cluster: the USV's (index N) is -1
    got = rx.where(mine)
    world, auv = got.world, got.receiver
    task = st.buf_task[world, got.cluster, net.member_index[auv]]  # [k, TASK_WIDTH]
    st.task_target[world, auv] = task[:, _T_TARGET].long()
    st.task_slot[world, auv] = task[:, _T_SLOT].long()
    st.task_group[world, auv] = task[:, _T_GROUP].long()
    st.task_phase[world, auv] = task[:, _T_PHASE]
    estimate = task[:, _T_EST].clone()
    estimate[:, 7] = estimate[:, 7] + (t[world] - got.sent_at)  # its age, plus the packet's flight
    st.task_est[world, auv] = estimate
    st.known_head[world, auv] = got.sender
    from_the_head = got.sender == st.head[world, got.cluster]
    st.head_heard_s[world, auv] = torch.where(from_the_head, got.sent_at, st.head_heard_s[world, auv])


def update_neighbour_tables(net: AcousticNetwork, rx: DueReceptions) -> None:
    """Step 2: every AUV that decoded a Loc_Reply or a Loc_Request records its sender's state."""
    st, N = net.state, net.n_agents
    got = rx.where(((rx.kind == LOC_REPLY) | (rx.kind == LOC_REQUEST)) & (rx.receiver < N))
    world, auv, sender = got.world, got.receiver, got.sender
    content = st.buf_reply[world, got.slot]
    st.nb_pos[world, auv, sender] = content[:, _R_POS]
    st.nb_vel[world, auv, sender] = content[:, _R_VEL]
    st.nb_stamp_s[world, auv, sender] = got.sent_at
    st.nb_known[world, auv, sender] = True


def fuse_detections(net: AcousticNetwork, rx: DueReceptions) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Step 3: each AUV's information sum of the detections of its own target ([B, N, 3, 3], [B, N, 3]),
    whether it used one ([B, N] bool), and its latest fix of every target (written to the state)."""
    st, B, N, M = net.state, net.num_envs, net.n_agents, net.n_targets
    got = rx.where((rx.kind == LOC_REPLY) & (rx.receiver < N))
    world, auv = got.world, got.receiver
    content = st.buf_reply[world, got.slot]
    detected, target = content[:, _R_VALID] > 0.5, content[:, _R_TARGET].long()
    information, position = content[:, _R_INFO].unflatten(-1, (3, 3)), content[:, _R_Z]
    information_vector = (information @ position.unsqueeze(-1)).squeeze(-1)
    of_own_target = (detected & (target == st.task_target[world, auv])).float()
    info = torch.zeros(B, N, 3, 3).index_put_((world, auv), information * of_own_target[:, None, None], accumulate=True)
    vec = torch.zeros(B, N, 3).index_put_((world, auv), information_vector * of_own_target[:, None], accumulate=True)
    used = torch.zeros(B, N).index_put_((world, auv), of_own_target, accumulate=True) > 0

    # The latest fix of every target: weights are the mean information (1 / variance) of a detection.
    weight = detected.float() * torch.diagonal(information, dim1=-2, dim2=-1).sum(-1) / 3.0
    key = (world * N + auv) * M + target  # (world, receiver, target)
    weight_sum = torch.zeros(B * N * M).index_add_(0, key, weight)
    weighted_position = torch.zeros(B * N * M, 3).index_add_(0, key, weight.unsqueeze(-1) * position)
    newest = torch.full((B * N * M,), -math.inf).scatter_reduce(
        0, key, torch.where(detected, got.sent_at, -math.inf), "amax"
    )
    fixed = (weight_sum > 0).view(B, N, M)
    mean = (weighted_position / weight_sum.clamp(min=1e-12).unsqueeze(-1)).view(B, N, M, 3)
    st.fix_pos = torch.where(fixed.unsqueeze(-1), mean, st.fix_pos)
    st.fix_var = torch.where(fixed, (1.0 / weight_sum.clamp(min=1e-12)).view(B, N, M), st.fix_var)
    st.fix_stamp_s = torch.where(fixed, newest.view(B, N, M), st.fix_stamp_s)
    return info, vec, used


def head_receptions(net: AcousticNetwork, rx: DueReceptions) -> torch.Tensor:
    """Step 4a: [B, N] bool, the head of AUV i's cluster decoded its Loc_Reply in this step."""
    at_head = rx.where((rx.kind == LOC_REPLY) & (rx.receiver == net.state.head[rx.world, rx.cluster]))
    reception = torch.zeros(net.num_envs, net.n_agents, dtype=torch.bool)
    reception[at_head.world, at_head.sender] = True
    return reception


def decoded_links(net: AcousticNetwork, rx: DueReceptions) -> torch.Tensor:
    """Step 4b: [B, N, N] bool, AUV i decoded a packet of AUV j in this step (and i == j)."""
    N = net.n_agents
    heard = rx.where((rx.receiver < N) & (rx.sender < N))
    topology = torch.eye(N, dtype=torch.bool).repeat(net.num_envs, 1, 1)
    topology[heard.world, heard.receiver, heard.sender] = True
    return topology


def reference_receive(net: AcousticNetwork, t: torch.Tensor, advance: torch.Tensor):
    """What `AcousticNetwork._receive` returns, and the same writes to `net.state`: topology
    [B, N, N], reception [B, N], and the fused information on every AUV's own target
    ([B, N, 3, 3], [B, N, 3], [B, N] bool). CPU tensors (it is the reference, not the fast path)."""
    rx = due_receptions(net, t, advance)
    take_local_tasks(net, rx, t)
    update_neighbour_tables(net, rx)
    info, vec, used = fuse_detections(net, rx)
    return decoded_links(net, rx), head_receptions(net, rx), info, vec, used
