"""The beacon network over the acoustic channel: timing, loss, shadowing, MAC, content, accounting.

The 4v2 band (one cluster on the whole band, 4 s cycle, AUV 0 elected head at launch):
Glo_Request at 0.000 s, Loc_Request 0.537 (488 bits, 0.488 s), Loc_Replies 1.330 (AUV 1),
1.860 (AUV 2), 2.389 (AUV 3), Glo_Reply 2.918; a Loc_Reply without a detection is 176 bits
(0.176 s).
"""

from __future__ import annotations

import pytest
import torch

from samarl.comms import beacons as bc
from samarl.comms import transmission
from samarl.comms.acoustic import AcousticNetwork
from samarl.comms.bands import traffic_budget
from samarl.comms.bands import band_channel
from samarl.comms.packets import LINK_CLASSES
from samarl.comms.beacons import BeaconType, bit_length
from samarl.comms.channel import sound_speed_m_s
from samarl.comms.quantize import quantize_ring_phase
from samarl.comms.schedule import ScheduleError, required_cycle_s
from samarl.env.config import ConfigError, load_config

from acoustic_harness import LOSSLESS, line_positions, make_network, network_input, run, sphere

LOC_REPLY = LINK_CLASSES.index("Loc_Reply")


def _slot(net: AcousticNetwork, beacon: BeaconType, follower: int | None = None) -> int:
    for s in range(net.S):
        if int(net.slot_kind[s]) == int(beacon) and (follower is None or int(net.slot_rank[s]) == follower):
            return s
    raise AssertionError(f"no {beacon} slot")


def _reply_ratio(net: AcousticNetwork) -> torch.Tensor:
    """Per world, the share of Loc_Replies that reached the head."""
    tally = net.state.tally[:, LOC_REPLY]
    return tally[:, 2] / tally[:, 1]


def test_delay_equals_range_over_sound_speed():
    net = make_network(**LOSSLESS)
    pos = line_positions(1, [100.0, 300.0, 700.0])
    run(net, pos, steps=3)
    slot = _slot(net, BeaconType.LOC_REPLY, follower=0)  # AUV 1's report, without a detection
    st = net.state
    assert int(st.buf_sender[0, slot]) == 1
    airtime = bit_length(BeaconType.LOC_REPLY, has_detection=0) / net.channel.bit_rate_bps
    dist = (torch.cat([pos[0], net.usv_pos.view(1, 3)]) - pos[0, 1]).norm(dim=-1)  # [R]
    expected = st.buf_send_s[0, slot] + airtime + dist / sound_speed_m_s(net.channel)
    receivers = torch.tensor([0, 2, 3, 4])  # everyone but the sender, the USV-GC included
    assert torch.allclose(st.buf_complete_s[0, slot, receivers], expected[receivers], atol=1e-5)
    assert st.buf_send_s[0, slot].item() == pytest.approx(1.330, abs=1e-3)


def test_a_packet_whose_reception_ends_after_the_step_is_applied_in_the_next_one():
    # AUV 3 reports at 2.389 s; its 0.176 s packet ends by t = 3 s only within 0.435 s (648 m) of it.
    net = make_network(**LOSSLESS)
    pos = line_positions(1, [700.0, 30.0, 10.0])  # AUV 1 is 690 m from AUV 3, AUV 2 20 m
    outs = run(net, pos, steps=4)
    at3, at4 = outs[3], outs[4]
    assert at3.neighbor_known[0, 2, 3] and not at3.neighbor_known[0, 1, 3]
    assert at4.neighbor_known[0, 1, 3]
    assert at3.topology[0, 2, 3] and not at3.topology[0, 1, 3] and at4.topology[0, 1, 3]
    # ages count from the header timestamp, the send time
    assert at4.neighbor_age_s[0, 1, 3].item() == pytest.approx(4.0 - 2.389, abs=2e-3)


def test_delivery_falls_with_range():
    B = 400
    net = make_network("4v2-interfered", num_envs=B, seed=1)
    far = torch.arange(B) % 2 == 1
    pos = line_positions(B, [100.0, 60.0, 80.0])
    pos[far, 1, 0] = 2500.0  # AUV 1 reports from 2.5 km in half the worlds
    run(net, pos, steps=40)
    tally = net.link_delivery_ratio()[:, 1, 0]  # AUV 1 -> head, per world
    near_ratio, far_ratio = tally[~far].mean().item(), tally[far].mean().item()
    assert near_ratio - far_ratio > 0.05, (near_ratio, far_ratio)


def test_delivery_falls_with_noise():
    B = 300
    pos = line_positions(B, [300.0, 300.0, 300.0])
    ratios = []
    for preset in ("4v2-calm", "4v2-interfered"):
        net = make_network(preset, num_envs=B, seed=2)
        run(net, pos, steps=40)
        ratios.append(_reply_ratio(net).mean().item())
    calm, interfered = ratios
    assert calm >= 0.95 and interfered < calm - 0.03, ratios


def test_a_packet_through_an_obstacle_is_lost():
    B = 8
    pos = line_positions(B, [200.0, 50.0, 50.0])
    pos[:, 2:, 1] = torch.tensor([40.0, -40.0])
    rock = sphere(B, (100.0, 0.0, -40.0), 20.0)  # on the path between AUV 0 and AUV 1 only
    net = make_network(num_envs=B, **LOSSLESS)
    run(net, pos, steps=12, obstacles=rock)
    st = net.state
    assert (st.link_tries[:, 1, 0] > 0).all() and (st.link_delivered[:, 1, 0] == 0).all()
    assert (st.link_tries[:, 0, 1] > 0).all() and (st.link_delivered[:, 0, 1] == 0).all()
    among = slice(1, 4)  # AUVs 1..3 see each other (the USV-GC's path to AUV 1 grazes the rock too)
    assert (st.link_tries[:, 1, 2:4] > 0).all()
    assert (st.link_delivered[:, among, among] == st.link_tries[:, among, among]).all()
    net = make_network(num_envs=B, **LOSSLESS)
    run(net, pos, steps=12)  # without the rock
    assert (net.state.link_delivered[:, 1, 0] == net.state.link_tries[:, 1, 0]).all()


def test_half_duplex_node_misses_what_arrives_while_it_sends():
    # A 20 m guard (13 ms) lets AUV 1's report (0.176 s) still be arriving at AUV 2, 300 m away,
    # when AUV 2's own slot opens 0.237 s after AUV 1's; AUV 3, as far on the other side, is not
    # sending then and hears it.
    pos = line_positions(1, [10.0, 310.0, -290.0])
    short = {**LOSSLESS, "network.schedule.guard_range_m": 20.0}
    net = make_network(**short)
    out = run(net, pos, steps=8)[-1]
    assert int(net.state.head[0, 0]) == 0
    assert out.neighbor_known[0, 0, 1] and out.neighbor_known[0, 3, 1] and not out.neighbor_known[0, 2, 1]
    full_duplex = make_network(**short, **{"network.channel.half_duplex": False})
    assert run(full_duplex, pos, steps=8)[-1].neighbor_known[0, 2, 1]


def test_tdma_with_the_guard_has_no_collisions_and_a_short_guard_collides():
    B = 20
    pos = line_positions(B, [50.0, 600.0, 650.0])  # far followers: their replies overlap at the head
    # The arena-diagonal guard (0.579 s; the cycle then needs 5.07 s) covers every link; the
    # preset's 455 m guard does not cover 650 m, nor does a 20 m one.
    full = make_network(
        num_envs=B, **LOSSLESS, **{"network.schedule.guard_range_m": None, "network.schedule.cycle_s": 6.0}
    )
    run(full, pos, steps=18)
    short = make_network(num_envs=B, **LOSSLESS, **{"network.schedule.guard_range_m": 20.0})
    run(short, pos, steps=12)
    assert (_reply_ratio(full) == 1.0).all()
    assert (_reply_ratio(short) < 0.9).all()


def test_aloha_collisions_occur_when_two_packets_overlap():
    B = 200
    pos = line_positions(B, [50.0, 60.0, 70.0])
    tdma = make_network(num_envs=B, seed=3, **LOSSLESS)
    run(tdma, pos, steps=40)
    aloha = make_network(num_envs=B, seed=3, **LOSSLESS, **{"network.schedule.mac": "aloha"})
    run(aloha, pos, steps=40)
    assert (_reply_ratio(tdma) == 1.0).all()
    lost = 1.0 - _reply_ratio(aloha).mean().item()
    assert 0.1 < lost < 0.8, lost  # pure ALOHA, 5 other packets of ~0.2 s in a 4 s cycle


def test_neighbour_ages_grow_without_delivery():
    net = make_network(**LOSSLESS)
    pos = line_positions(1, [50.0, 60.0, 70.0])
    out = run(net, pos, steps=4)[-1]
    assert out.neighbor_known[0, 0, 1]
    stamp = 4.0 - out.neighbor_age_s[0, 0, 1].item()
    alive = torch.tensor([[True, False, True, True]])
    for k in range(5, 14):  # AUV 1 is dead: nothing more arrives from it
        out = net.exchange(network_input(net, pos, float(k), alive=alive))
        assert out.neighbor_age_s[0, 0, 1].item() == pytest.approx(k - stamp, abs=1e-4)
        assert out.neighbor_age_s[0, 0, 2].item() < net.cycle + net.dt  # AUV 2 keeps reporting, once a cycle
    assert out.neighbor_known[0, 0, 1]  # still known, from its last report


def test_neighbours_are_unknown_until_first_heard():
    net = make_network(**LOSSLESS)
    outs = run(net, line_positions(1, [50.0, 60.0, 70.0]), steps=3)
    assert not outs[0].neighbor_known.any()  # the launch plan is not a reception
    assert not outs[1].neighbor_known[0, 1:, 0].any()  # the Loc_Request (0.537 + 0.488 s) is still on the air
    assert outs[2].neighbor_known[0, 1:, 0].all()  # the followers have heard their head
    assert outs[3].neighbor_known[0, 0, 1:].all()  # and the head its followers


def test_followers_learn_their_heads_state_from_the_loc_request():
    net = make_network(**LOSSLESS)
    pos = line_positions(1, [50.0, 60.0, 70.0])
    pos[0, 0] = torch.tensor([-12.34567, 45.67891, -33.33333])
    vel = torch.zeros(1, 4, 3)
    vel[0, 0] = torch.tensor([0.98765, -1.23456, 0.04321])
    out = run(net, pos, steps=2, vel_est=vel)[-1]
    assert int(net.state.head[0, 0]) == 0
    est = bc.TargetEstimate(0, (0.0, 0.0, -10.0), (0.0, 0.0, 0.0), 1.0, 0.0, 0.0)
    msg = bc.LocRequest(
        bc.Header(1, bc.BROADCAST_ADDRESS, 0, 0.537),
        0,
        4.0,
        bc.AUVState(tuple(pos[0, 0].tolist()), tuple(vel[0, 0].tolist())),
        (bc.LocalTask(0, 0, 0),),
        (est,),
    )
    got = bc.decode(bc.encode(msg)).head_state
    for i in (1, 2, 3):
        assert out.neighbor_known[0, i, 0]
        assert out.neighbor_pos[0, i, 0].tolist() == list(torch.tensor(got.position, dtype=torch.float32))
        assert out.neighbor_vel[0, i, 0].tolist() == list(torch.tensor(got.velocity, dtype=torch.float32))
        assert out.neighbor_age_s[0, i, 0].item() == pytest.approx(2.0 - 0.537, abs=2e-3)  # from its timestamp


def test_the_other_clusters_overhear_a_head_too():
    net = make_network("12v4-calm", **LOSSLESS)
    xs = [10.0 * k for k in range(1, 12)]
    out = run(net, line_positions(1, xs), steps=7)[-1]  # one 7 s cycle
    heads = net.state.head[0].tolist()
    assert heads == [0, 6]
    assert out.neighbor_known[0, 1:6, 6].all() and out.neighbor_known[0, 7:, 0].all()


def test_followers_act_on_the_last_local_task():
    net = make_network(**LOSSLESS)
    B = 1
    pos = line_positions(B, [50.0, 60.0, 70.0])
    first = torch.tensor([[0, 0, 1, 1]])
    run(net, pos, steps=3, head_assignment=first)
    second = torch.tensor([[0, 1, 0, 1]])
    rock = sphere(B, (0.0, 30.0, -40.0), 10.0)
    pos_cut = pos.clone()
    pos_cut[0, 3] = torch.tensor([0.0, 60.0, -40.0])  # AUV 3 behind the rock: it will miss the new task
    out3 = net.exchange(network_input(net, pos_cut, 3.0, head_assignment=second, obstacles=rock))
    assert out3.assignment.tolist() == first.tolist()  # the new decision is not on the air yet
    out4 = net.exchange(network_input(net, pos_cut, 4.0, head_assignment=second, obstacles=rock))
    out5 = net.exchange(network_input(net, pos_cut, 5.0, head_assignment=second, obstacles=rock))
    out6 = net.exchange(network_input(net, pos_cut, 6.0, head_assignment=second, obstacles=rock))
    assert out4.assignment.tolist() == first.tolist()
    assert out5.assignment[0, 1:].tolist() == first[0, 1:].tolist()  # the Loc_Request of 4.537 s ends after 5 s
    assert out6.assignment[0, :3].tolist() == [0, 1, 0]
    assert out6.assignment[0, 3].item() == 1  # AUV 3 acts on the last task it received
    assert net.state.head_heard_s[0, 3].item() < net.state.head_heard_s[0, 1].item()


def test_the_batched_fields_equal_the_codec_round_trip():
    B, N = 64, 4
    gen = torch.Generator().manual_seed(5)
    pos = torch.stack(
        [
            torch.rand(B, N, generator=gen) * 600 - 300,
            torch.rand(B, N, generator=gen) * 600 - 300,
            -torch.rand(B, N, generator=gen) * 150 - 1,
        ],
        -1,
    )
    vel = torch.rand(B, N, 3, generator=gen) * 6 - 3
    reward = torch.rand(B, N, generator=gen) * 80 - 40
    rel = torch.rand(B, N, 3, generator=gen) * 1000 - 500  # beyond +-409.6: saturates in both paths
    est_pos = torch.rand(B, 2, 3, generator=gen) * 700 - 350
    est_vel = torch.rand(B, 2, 3, generator=gen) * 12 - 6
    est_std, est_age = torch.rand(B, 2, generator=gen) * 80, torch.rand(B, 2, generator=gen) * 200
    phase = torch.rand(B, 2, generator=gen) * 20 - 10  # any angle: wraps in both paths
    net = make_network(num_envs=B, **LOSSLESS)
    inp = network_input(
        net,
        pos,
        1.0,
        vel_est=vel,
        instant_reward=reward,
        det_rel_pos=rel,
        det_valid=torch.ones(B, N, dtype=torch.bool),
        head_est_pos=est_pos,
        head_est_vel=est_vel,
        head_est_std=est_std,
        head_est_age_s=est_age,
        head_ring_phase=phase,
    )
    reply, task = transmission.packet_contents(net, inp)
    header = bc.Header(bc.auv_address(1), bc.auv_address(0), 0, 1.0)
    for b in range(0, B, 7):
        for i in range(N):
            msg = bc.LocReply(
                header,
                bc.AUVState(tuple(pos[b, i].tolist()), tuple(vel[b, i].tolist())),
                float(reward[b, i]),
                0,
                bc.TargetDetection(0, tuple(rel[b, i].tolist())),
            )
            out = bc.decode(bc.encode(msg))
            assert reply[b, i, 0:3].tolist() == list(torch.tensor(out.auv_state.position, dtype=torch.float32))
            assert reply[b, i, 3:6].tolist() == list(torch.tensor(out.auv_state.velocity, dtype=torch.float32))
            assert reply[b, i, 6].item() == torch.tensor(out.instant_reward, dtype=torch.float32).item()
            offset = reply[b, i, 19:22] - reply[b, i, 0:3]  # the receiver's measured target minus the sender
            decoded = torch.tensor(out.detection.relative_position, dtype=torch.float32)
            assert torch.allclose(offset, decoded, atol=1e-4)
        estimates = tuple(
            bc.TargetEstimate(
                j,
                tuple(est_pos[b, j].tolist()),
                tuple(est_vel[b, j].tolist()),
                float(est_std[b, j]),
                float(est_age[b, j]),
                float(phase[b, j]),
            )
            for j in range(2)
        )
        tasks = tuple(bc.LocalTask(i, j, k) for i, (j, k) in enumerate([(0, 0), (0, 1), (1, 0), (1, 1)]))
        head = bc.AUVState(tuple(pos[b, 0].tolist()), tuple(vel[b, 0].tolist()))  # AUV 0 heads the cluster
        req = bc.decode(bc.encode(bc.LocRequest(header, 0, 1.0, head, tasks, estimates)))
        # The head's own state rides in its Loc_Request as in a Loc_Reply: the same row of `reply`.
        assert reply[b, 0, 0:3].tolist() == list(torch.tensor(req.head_state.position, dtype=torch.float32))
        assert reply[b, 0, 3:6].tolist() == list(torch.tensor(req.head_state.velocity, dtype=torch.float32))
        for i in range(N):
            e = req.target_estimates[int(task[b, 0, i, 0])]
            want = torch.tensor(
                [*e.position, *e.velocity, e.position_std_m, e.age_s, e.ring_phase_rad], dtype=torch.float32
            )
            assert task[b, 0, i, 3:12].tolist() == want.tolist()


def test_a_receiver_holds_exactly_what_the_codec_delivers():
    net = make_network(**LOSSLESS)
    pos = line_positions(1, [50.0, 60.0, 70.0])
    pos[0, 1] = torch.tensor([12.34567, -45.67891, -33.33333])
    vel = torch.zeros(1, 4, 3)
    vel[0, 1] = torch.tensor([1.23456, -0.98765, 0.01234])
    out = run(net, pos, steps=3, vel_est=vel)[-1]
    msg = bc.LocReply(
        bc.Header(2, 1, 0, 1.234), bc.AUVState(tuple(pos[0, 1].tolist()), tuple(vel[0, 1].tolist())), 0.0, 0, None
    )
    got = bc.decode(bc.encode(msg)).auv_state
    assert out.neighbor_pos[0, 0, 1].tolist() == list(torch.tensor(got.position, dtype=torch.float32))
    assert out.neighbor_vel[0, 0, 1].tolist() == list(torch.tensor(got.velocity, dtype=torch.float32))


def test_overheard_detections_of_the_same_target_are_fused():
    # AUVs 0, 1 track target 0 and AUVs 2, 3 target 1; each reports a detection 25 m east of itself.
    net = make_network(**LOSSLESS)
    pos = line_positions(1, [50.0, 60.0, 70.0])
    rel = torch.zeros(1, 4, 3)
    rel[0, :, 0] = 25.0
    info = (4.0 * torch.eye(3)).expand(1, 4, 3, 3)
    outs = run(net, pos, steps=8, det_valid=torch.ones(1, 4, dtype=torch.bool), det_rel_pos=rel, det_info=info)
    mate = {0: 1, 1: None, 2: 3, 3: 2}  # the teammate on the same target that sends Loc_Replies (0 is the head)
    fused = {i: 0 for i in range(4)}
    for out in outs:
        for i, j in mate.items():
            if out.target_info_valid[0, i]:
                assert j is not None
                assert torch.allclose(out.target_info[0, i], 4.0 * torch.eye(3))  # one report, never another target's
                assert torch.allclose(out.target_info_vec[0, i], 4.0 * (pos[0, j] + rel[0, j]), atol=1e-3)
                fused[i] += 1
    assert fused[0] == fused[2] == fused[3] == 2 and fused[1] == 0  # once per cycle, two cycles
    # The head keeps every report as its latest fix of that target, whichever it tracks.
    fix = net.head_view()
    assert torch.allclose(
        fix.fix_pos[0], torch.stack([pos[0, 1] + rel[0, 1], (pos[0, 2] + pos[0, 3]) / 2 + rel[0, 2]]), atol=1e-3
    )


def test_bits_sent_are_the_codec_bits_of_the_packets_sent():
    net = make_network(**LOSSLESS)
    outs = run(net, line_positions(1, [50.0, 60.0, 70.0]), steps=4)
    bits = torch.stack([o.bits_sent[0] for o in outs]).sum(0)  # one cycle of sends in steps 1..4
    loc_request = bit_length(BeaconType.LOC_REQUEST, n_tasks=4, n_estimates=2)
    glo_reply = bit_length(BeaconType.GLO_REPLY, n_members=4, n_progress=2)
    reply = bit_length(BeaconType.LOC_REPLY, has_detection=0)
    assert bits.tolist() == [loc_request + glo_reply, reply, reply, reply]


def test_delivery_counts_and_latency_by_beacon_type():
    net = make_network(**LOSSLESS)
    outs = run(net, line_positions(1, [50.0, 60.0, 70.0]), steps=8)
    report = net.traffic()
    assert report["Loc_Request"]["expected"] == 6 and report["Loc_Request"]["delivery_ratio"] == 1.0
    assert report["Loc_Reply"]["expected"] == 6 and report["Loc_Reply overheard"]["expected"] == 12
    assert 0.176 < report["Loc_Reply"]["latency_s"] < 0.176 + 80 / 1490
    assert sum(o.delivered.item() for o in outs) == sum(o.expected.item() for o in outs) > 0


def test_infeasible_cycle_fails_at_load_time_with_the_numbers():
    with pytest.raises(ConfigError) as err:
        load_config("12v4-calm", {"network.schedule.cycle_s": 5.0})
    cfg = load_config("12v4-calm")
    band = cfg.network.model_copy(update={"channel": band_channel(cfg.network, 2)})
    need = required_cycle_s(1, [6], [2], 600.0, 160.0, band)
    msg = str(err.value)
    assert f"needs {need:.3f} s" in msg and "cycle_s=5 s" in msg and "at 500 bit/s" in msg
    assert "2 cluster bands of 2.5 kHz" in msg


def test_infeasible_cycle_fails_when_the_network_is_built():
    cfg = load_config("4v2-calm", {"network.kind": "ideal", "network.schedule.cycle_s": 3.0})  # ideal: not checked
    need = required_cycle_s(1, [4], [2], 600.0, 160.0, cfg.network)
    with pytest.raises(ScheduleError, match=rf"needs {need:.3f} s but schedule\.cycle_s=3 s"):
        AcousticNetwork(
            cfg.network, 1, 4, 2, "cpu", arena_size_m=600.0, depth_m=160.0, dt_s=1.0, generator=torch.Generator()
        )


def test_traffic_budget_against_capacity_and_naive_broadcast():
    cfg = load_config("12v4-calm")
    budget = traffic_budget(cfg.network, 12, 4, 600.0, 160.0, 1.0)
    assert budget["capacity_bps"] == 1000.0
    assert 0 < budget["beacon_share_of_capacity"] < 1.0  # the cycle fits the modem
    assert budget["naive_share_of_capacity"] > 1.0  # all-to-all unicast of the same reports does not
    assert budget["naive_bits_per_auv_s"] > 5 * budget["beacon_bits_per_auv_s"]


def test_the_head_acts_on_its_own_decision_at_once():
    net = make_network(**LOSSLESS)
    pos = line_positions(1, [50.0, 60.0, 70.0])
    run(net, pos, steps=2, head_assignment=torch.tensor([[0, 0, 1, 1]]))
    out = net.exchange(network_input(net, pos, 3.0, head_assignment=torch.tensor([[1, 0, 0, 1]])))
    assert out.assignment.tolist() == [[1, 0, 1, 1]]  # the head at once, the followers at the next Loc_Request


def test_the_ring_phase_reaches_the_followers_with_the_loc_request():
    net = make_network(**LOSSLESS)
    pos = line_positions(1, [50.0, 60.0, 70.0])
    first, second = torch.tensor([[0.5, -2.0]]), torch.tensor([[3.0, 7.5]])  # per target [rad]; 7.5 wraps
    run(net, pos, steps=3, head_ring_phase=first)
    target = torch.arange(4) * 2 // 4
    was, now = quantize_ring_phase(first)[0, target], quantize_ring_phase(second)[0, target]
    out = net.exchange(network_input(net, pos, 4.0, head_ring_phase=second))
    assert out.ring_phase[0, 0] == now[0] and torch.equal(out.ring_phase[0, 1:], was[1:])  # the head at once
    for t in (5.0, 6.0):  # the Loc_Request of 4.537 s (0.488 s on the air) has ended by 6 s
        out = net.exchange(network_input(net, pos, t, head_ring_phase=second))
    assert torch.equal(out.ring_phase[0], now)
