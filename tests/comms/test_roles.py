"""Roles: LC-AUV election by link-quality degree, re-election after silence, followers re-learn the head."""

from __future__ import annotations

import torch

from samarl.comms.config import ChannelConfig
from samarl.comms.roles import (
    FOLLOWER,
    HEAD,
    elect_heads,
    expected_delivery,
    follower_rank,
    link_quality_degree,
    role_of_agents,
)

from acoustic_harness import LOSSLESS, line_positions, make_network, network_input, run, sphere


def test_the_member_with_most_good_links_is_elected():
    quality = torch.tensor([[[0, 0.95, 0.2, 0.2], [0.95, 0, 0.95, 0.95], [0.2, 0.95, 0, 0.2], [0.2, 0.95, 0.2, 0]]])
    counted = ~torch.eye(4, dtype=torch.bool).unsqueeze(0)
    degree = link_quality_degree(quality, counted, 0.9)
    assert degree.tolist() == [[1, 3, 1, 1]]
    head = elect_heads(degree, torch.ones(1, 4, dtype=torch.bool), torch.zeros(4, dtype=torch.long), 1)
    assert head.tolist() == [[1]]


def test_ties_go_to_the_lowest_index_and_each_cluster_elects_its_own():
    degree = torch.tensor([[2, 2, 2, 1, 1, 1]])
    cluster = torch.tensor([0, 0, 0, 1, 1, 1])
    head = elect_heads(degree, torch.ones(1, 6, dtype=torch.bool), cluster, 2)
    assert head.tolist() == [[0, 3]]


def test_only_candidates_are_elected_and_an_empty_cluster_has_no_head():
    degree = torch.tensor([[5, 1, 0, 0]])
    candidate = torch.tensor([[False, True, False, False]])
    head = elect_heads(degree, candidate, torch.tensor([0, 0, 1, 1]), 2)
    assert head.tolist() == [[1, -1]]


def test_roles_and_follower_ranks():
    head = torch.tensor([[2, 3]])
    cluster = torch.tensor([0, 0, 0, 1, 1])
    place = torch.tensor([0, 1, 2, 0, 1])
    assert role_of_agents(head, 5).tolist() == [[FOLLOWER, FOLLOWER, HEAD, HEAD, FOLLOWER]]
    assert follower_rank(head, cluster, place).tolist() == [[0, 1, -1, -1, 0]]
    assert follower_rank(torch.tensor([[0, 4]]), cluster, place).tolist() == [[-1, 0, 1, 0, -1]]


def test_expected_delivery_is_zero_behind_an_obstacle_and_falls_with_range():
    cfg = ChannelConfig(wind_m_s=12.0, burst_fraction=0.15)
    d = torch.tensor([100.0, 6000.0, 100.0])
    p = expected_delivery(d, 224, cfg, blocked=torch.tensor([False, False, True]))
    assert p[0] > 0.8 and p[1] < p[0] and p[2] == 0.0


def test_an_obstacle_costs_a_candidate_its_degree():
    # AUV 0 cannot reach AUVs 2 and 3 through the rock; AUV 1, off the line, reaches everyone.
    pos = line_positions(1, [110.0, 200.0, 210.0])
    pos[0, 1, 1] = 80.0
    rock = sphere(1, (110.0, 0.0, -40.0), 30.0)
    net = make_network(**LOSSLESS)
    net.reset(torch.arange(1), network_input(net, pos, 0.0, obstacles=rock))
    assert int(net.state.head[0, 0]) == 1
    net.reset(torch.arange(1), network_input(net, pos, 0.0))
    assert int(net.state.head[0, 0]) == 0


def test_a_silent_head_is_replaced_within_the_silence_cycles_and_followers_learn_the_new_one():
    net = make_network(**LOSSLESS)
    pos = line_positions(1, [50.0, 60.0, 70.0])
    run(net, pos, steps=6)
    assert int(net.state.head[0, 0]) == 0 and (net.state.known_head[0] == 0).all()
    alive = torch.tensor([[False, True, True, True]])  # the LC-AUV dies at t = 6 s
    silence = net.cfg.roles.silence_cycles * net.cycle
    new_head_at, learnt_at = None, None
    for k in range(7, 40):
        out = net.exchange(network_input(net, pos, float(k), alive=alive))
        head = int(net.state.head[0, 0])
        if head != 0 and new_head_at is None:
            new_head_at = k
            assert out.replan[0] and out.roles[0, head] == 1 and out.roles[0, 0] == 0
        followers = [i for i in (1, 2, 3) if i != head]
        if (
            new_head_at is not None
            and learnt_at is None
            and all(int(net.state.known_head[0, i]) == head for i in followers)
        ):
            learnt_at = k
    # The last Loc_Request of the dead head was heard at 4.537 s: silence is declared after 4.537 + 12 s.
    assert new_head_at is not None and new_head_at <= 6 + silence + net.dt
    assert new_head_at > 4.537 + silence - net.dt
    assert learnt_at is not None and learnt_at <= new_head_at + net.cycle + net.dt
    assert int(net.state.head[0, 0]) == 1  # equal degrees: the lowest index among the live ones


def test_a_live_head_in_range_keeps_its_role():
    B = 16
    net = make_network("4v2-interfered", num_envs=B, seed=4)
    pos = line_positions(B, [100.0, 150.0, 200.0])
    outs = run(net, pos, steps=120)  # 30 cycles of the interfered channel
    assert all((o.roles[:, 0] == 1).all() for o in outs)
