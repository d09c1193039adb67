"""Roles of the beacon network (docs/communication.md): one USV-GC, one LC-AUV (cluster head) per cluster, followers.

Clusters are the contiguous blocks of `samarl.comms.network.cluster_of_agents` (one cluster up
to `max_cluster_size` AUVs, else ceil(N / size)). Inside a cluster the LC-AUV is the member with
the best *link-quality degree*: the number of other members it expects to reach, i.e. whose
link has an expected delivery probability above `roles.election_threshold`; ties go to the
lowest AUV index. Every candidate computes its degree from what it knows: its own position and
the positions of the members in its neighbour table (as last heard, or the launch plan). The
exchange of the degrees themselves is not modelled: the members are taken to agree on the
result (it would ride on the next cycle's beacons).

A cluster re-elects when no live follower has heard a Loc_Request from its LC-AUV for
`roles.silence_cycles` beacon cycles (the head is dead or out of range); the silent head is not
a candidate. Followers learn the new head from its first Loc_Request.
"""

from __future__ import annotations

import torch

from samarl.comms.channel import packet_success_probability
from samarl.comms.config import ChannelConfig

FOLLOWER, HEAD = 0, 1  # values of the role tensor (info["roles"])


def expected_delivery(
    distance_m: torch.Tensor, bits: int, cfg: ChannelConfig, blocked: torch.Tensor | None = None
) -> torch.Tensor:
    """Delivery probability a node can predict from geometry alone, same shape as distance_m.

    P(decoded at the mean SNR, no fading) times the share of packets outside noise bursts
    (1 - burst_fraction: a burst drowns the far links that matter here); zero behind an obstacle.
    """
    p = packet_success_probability(distance_m, bits, cfg) * (1.0 - cfg.burst_fraction)
    return p if blocked is None else p.masked_fill(blocked, 0.0)


def link_quality_degree(quality: torch.Tensor, counted: torch.Tensor, threshold: float) -> torch.Tensor:
    """Degree of every node: how many links it expects to carry a packet with probability > threshold.

    quality: [B, N, N] expected delivery from i to j; counted: [B, N, N] bool, j is a member of
    i's cluster that i believes alive (j != i). Returns [B, N] long.
    """
    return ((quality > threshold) & counted).sum(-1)


def elect_heads(degree: torch.Tensor, candidate: torch.Tensor, cluster: torch.Tensor, n_clusters: int) -> torch.Tensor:
    """LC-AUV of every cluster: the candidate of highest degree, ties to the lowest index.

    degree: [B, N] long; candidate: [B, N] bool; cluster: [N] long. Returns head [B, C] long,
    -1 for a cluster without a candidate.
    """
    B, N = degree.shape
    index = torch.arange(N, device=degree.device)
    score = degree * (N + 1) + (N - index)  # [B, N]: the degree first, then the lower index
    member = torch.nn.functional.one_hot(cluster, n_clusters).bool()  # [N, C]
    eligible = candidate.unsqueeze(-1) & member.unsqueeze(0)  # [B, N, C]
    scored = torch.where(eligible, score.unsqueeze(-1), torch.full_like(score.unsqueeze(-1), -1))
    best, head = scored.max(dim=1)  # [B, C]
    return torch.where(best >= 0, head, torch.full_like(head, -1))


def role_of_agents(head: torch.Tensor, n_agents: int) -> torch.Tensor:
    """[B, N] long role: HEAD for the LC-AUVs in head [B, C], FOLLOWER for the rest."""
    index = torch.arange(n_agents, device=head.device)
    return (head.unsqueeze(-1) == index).any(1).long()


def follower_rank(head: torch.Tensor, cluster: torch.Tensor, member_index: torch.Tensor) -> torch.Tensor:
    """Loc_Reply slot of every AUV: its place among its cluster's followers, -1 for the head.

    head: [B, C]; cluster, member_index: [N] (cluster and place of each AUV in it). The followers
    keep their member order with the head left out, so rank = place - (head comes before).
    """
    index = torch.arange(cluster.shape[0], device=head.device)
    head_of = head[:, cluster]  # [B, N]
    head_place = member_index[head_of.clamp(min=0)]  # [B, N]
    rank = member_index - (head_place < member_index).long()
    return torch.where(head_of == index, torch.full_like(rank, -1), rank)
