"""The environment over the acoustic beacon network: the default of every preset, faults of the
LC-AUV, the heads' knowledge, the ring phase of the Local_task, and the traffic figures in the
episode metrics against a naive all-to-all broadcast and the modem's capacity."""

from __future__ import annotations

import math

import pytest
import torch

import samarl
from samarl.comms.acoustic import AcousticNetwork
from samarl.comms.network import IdealNetwork, naive_broadcast_bits
from samarl.comms.quantize import quantize_ring_phase
from samarl.env.metrics import MetricTracker
from samarl.env.config import ConfigError, load_config, preset_names
from samarl.env.scripted import ScriptedController


def _idle(obs: torch.Tensor) -> torch.Tensor:
    return torch.zeros(*obs.shape[:2], 3)


def _episode(env, policy):
    """Run the episode; returns the last step's result and the roles of every step [T, B, N]."""
    r = env.reset()
    roles = []
    while not r.truncated.all():
        r = env.step(policy(r.obs))
        roles.append(r.info["roles"])
    return r, torch.stack(roles)


@pytest.mark.parametrize("preset", preset_names())
def test_every_preset_runs_the_acoustic_network_by_default(preset):
    assert load_config(preset).network.kind == "acoustic"
    env = samarl.make_env(preset, num_envs=1, seed=0)
    assert isinstance(env.network, AcousticNetwork)
    env.reset()
    r = env.step(torch.zeros(1, env.n_agents, 3))
    assert r.info["roles"].shape == (1, env.n_agents)
    assert (r.info["roles"].sum(-1) == env.n_clusters).all()  # one LC-AUV per cluster


def test_the_ideal_network_is_still_available():
    env = samarl.make_env("4v2-calm", num_envs=1, seed=0, overrides={"network.kind": "ideal"})
    assert isinstance(env.network, IdealNetwork)


def test_failed_auvs_must_be_agents_of_the_preset():
    with pytest.raises(ConfigError, match="failed_auvs"):
        load_config("4v2-calm", {"episode.failed_auvs": [4]})


@pytest.mark.parametrize("how", ["configuration", "runtime"])
def test_killing_the_lc_auv_yields_a_new_one_within_three_cycles_and_tracking_continues(how):
    B, kill_at = 4, 50
    episode = {"max_steps": 160}
    if how == "configuration":
        episode |= {"failed_auvs": [0], "fail_at_step": kill_at}
    env = samarl.make_env("4v2-calm", num_envs=B, seed=11, episode=episode)
    policy = ScriptedController.for_env(env)
    r = env.reset()
    roles = []
    while not r.truncated.all():
        if how == "runtime" and int(env.worlds.step_count[0]) == kill_at:
            env.fail_agents(torch.arange(B), [0])
        r = env.step(policy(r.obs))
        roles.append(r.info["roles"])
    roles = torch.stack(roles)  # [T, B, N], row t is step t + 1
    assert (roles[:kill_at, :, 0] == 1).all()  # AUV 0 heads until it dies
    silence = env.network.silence_s
    within = kill_at + int(silence) + 1
    assert (roles[within - 1, :, 0] == 0).all() and (roles[within - 1, :, 1:].sum(-1) == 1).all()
    assert (roles[within - 1 :, :, 1:].sum(-1) == 1).all()  # and it stays one head
    idle = samarl.make_env(
        "4v2-calm", num_envs=B, seed=11, episode={**episode, "failed_auvs": [0], "fail_at_step": kill_at}
    )
    r_idle, _ = _episode(idle, _idle)
    accuracy, idle_accuracy = (
        r.info["episode"]["accuracy"].mean().item(),
        r_idle.info["episode"]["accuracy"].mean().item(),
    )
    assert accuracy > 0.35 and accuracy > idle_accuracy + 0.3, (accuracy, idle_accuracy)


def test_episode_metrics_report_the_delivery_and_bits_the_network_counted():
    env = samarl.make_env("4v2-interfered", num_envs=4, seed=3, episode={"max_steps": 80})
    policy = ScriptedController.for_env(env)
    r = env.reset()
    before = env.network.state.tally.clone()  # the Glo_Request sent at t = 0, before the first step
    while not r.truncated.all():
        r = env.step(policy(r.obs))
    ep = r.info["episode"]
    tally = env.network.state.tally - before  # [B, classes, 4]: all classes but "overheard" are addressed
    addressed = tally[:, [0, 1, 2, 4]]
    ratio = addressed[..., 2].sum(-1) / addressed[..., 1].sum(-1)
    assert torch.allclose(ep["delivery_ratio"], ratio)
    assert (ep["delivery_ratio"] < 1.0).all() and (ep["delivery_ratio"] > 0.7).all()
    bits = env.network.state.bits_total[:, : env.n_agents].sum(-1) / (80 * env.n_agents)
    assert torch.allclose(ep["bits_per_auv_s"], bits)
    assert (ep["bits_per_auv_s"] > 30).all()


def test_topology_and_reception_are_what_arrived():
    env = samarl.make_env("4v2-calm", num_envs=2, seed=5, episode={"max_steps": 40})
    policy = ScriptedController.for_env(env)
    r = env.reset()
    receptions, links = [], []
    while not r.truncated.all():
        r = env.step(policy(r.obs))
        receptions.append(r.extras["reception"].clone())
        links.append(r.extras["topology"].clone())
    reception, topology = torch.stack(receptions), torch.stack(links)  # [T, B, N], [T, B, N, N]
    followers = r.info["roles"] == 0
    per_cycle = env.network.cycle / env.dt
    counts = reception.sum(0)  # a follower's report reaches the head at most once per cycle
    assert (counts[followers] <= 40 / per_cycle + 1).all() and (counts[followers] > 0).all()
    heard = topology & ~torch.eye(env.n_agents, dtype=torch.bool)
    assert heard.float().mean() < 0.5  # links carry a packet in some steps only
    assert heard.any(0).any(0).sum() > 0


def test_the_heads_allocate_from_what_they_have_heard():
    env = samarl.make_env("4v2-calm", num_envs=2, seed=6, episode={"max_steps": 100})
    policy = ScriptedController.for_env(env)
    r = env.reset()
    for _ in range(10):
        r = env.step(policy(r.obs))
    view = env.network.head_view()
    head = env.network.state.head[:, 0]
    b = torch.arange(2)
    followers = r.info["roles"] == 0
    assert (view.member_age_s[followers] > 0).all()  # what the head knows is a few seconds old
    assert torch.equal(view.member_pos[b, head], env.worlds.ego.pos[b, head])  # and it knows itself now
    table = env.network.state.nb_pos[b, head]  # [B, N, 3] the head's neighbour table
    assert torch.equal(view.member_pos[followers], table[followers])
    assert not torch.equal(view.member_pos[followers], env.worlds.ego.pos[followers])
    decisions = []
    for _ in range(90):
        r = env.step(policy(r.obs))
        decisions.append(env.worlds.task_target.clone())
    decisions = torch.stack(decisions)  # [T, B, N]
    counts = torch.nn.functional.one_hot(decisions, env.n_targets).sum(-2)  # [T, B, M]
    assert ((counts.max(-1).values - counts.min(-1).values) <= 1).all()  # balanced
    assert (decisions[1:] != decisions[:-1]).any(-1).sum() <= 4  # and stable: a rare re-assignment


def test_a_dead_follower_leaves_the_plan_once_the_head_stops_hearing_it():
    env = samarl.make_env(
        "4v2-calm", num_envs=4, seed=7, episode={"max_steps": 80, "failed_auvs": [2], "fail_at_step": 20}
    )
    policy = ScriptedController.for_env(env)
    r = env.reset()
    plan = []
    while not r.truncated.all():
        r = env.step(policy(r.obs))
        plan.append(env.network.head_view().member_alive[:, 2].clone())
    believed = torch.stack(plan)  # [T, B]
    assert believed[:20].all()
    silence = env.network.silence_s
    assert not believed[20 + int(silence) + int(env.network.cycle)].any()
    live = env.worlds.task_target[:, [0, 1, 3]]
    counts = torch.nn.functional.one_hot(live, 2).sum(1)
    assert (counts.max(-1).values - counts.min(-1).values <= 1).all()


def test_naive_all_to_all_bits_match_a_hand_count():
    # 4 AUVs, two with a detection: every cycle each sends 3 addressed Loc_Replies, of 224 bits
    # with the detection and 176 without: (2 * 224 + 2 * 176) * 3 = 2400 bits per 4 s cycle, so
    # 600 bits per 1 s step, 150 bits per AUV per second, 0.6 of a 1000 bit/s modem.
    alive = torch.ones(1, 4, dtype=torch.bool)
    det = torch.tensor([[True, True, False, False]])
    assert naive_broadcast_bits(alive, det, cycle_s=4.0, dt_s=1.0).item() == 600.0
    # AUV 3 dead: 3 live AUVs, 2 addressees each, (224 + 224 + 176) * 2 / 4 per step.
    assert naive_broadcast_bits(torch.tensor([[True, True, True, False]]), det, 4.0, 1.0).item() == 312.0
    tracker = MetricTracker(1, 4, 2, ("track",), 30.0, 8, 1.0, torch.device("cpu"), capacity_bps=1000.0)
    for t in range(8):
        tracker.update(
            torch.tensor([t]),
            torch.full((1, 4), 30.0),
            torch.zeros(1, 2),
            torch.tensor([5.0]),
            torch.zeros(1, 4, dtype=torch.bool),
            torch.zeros(1, 4),
            torch.zeros(1, 4, 1),
            torch.tensor([100.0]),
            torch.zeros(1),
            torch.zeros(1),
            naive_broadcast_bits(alive, det, 4.0, 1.0),
        )
    ep = tracker.summarize(torch.tensor([0]))
    assert ep["naive_bits_per_auv_s"].item() == 150.0 and ep["naive_load_share"].item() == pytest.approx(0.6)
    assert ep["bits_per_auv_s"].item() == 25.0 and ep["load_share"].item() == pytest.approx(0.1)


def test_the_beacons_need_fewer_bits_than_a_naive_all_to_all_broadcast_at_12v4():
    env = samarl.make_env("12v4-calm", num_envs=2, seed=8, episode={"max_steps": 28})  # four 7 s cycles
    policy = ScriptedController.for_env(env)
    r = env.reset()
    while not r.truncated.all():
        r = env.step(policy(r.obs))
    ep = r.info["episode"]
    n, cycle = env.n_agents, env.network.cycle
    # The naive scheme: 11 addressed Loc_Replies of 176 or 224 bits per AUV per 7 s cycle.
    assert (
        (ep["naive_bits_per_auv_s"] >= (n - 1) * 176 / cycle) & (ep["naive_bits_per_auv_s"] <= (n - 1) * 224 / cycle)
    ).all()
    assert (ep["bits_per_auv_s"] < ep["naive_bits_per_auv_s"] / 5).all()
    assert (ep["load_share"] < 1.0).all() and (ep["naive_load_share"] > 3.0).all()  # the modem holds only the beacons
    assert torch.allclose(ep["load_share"], ep["bits_per_auv_s"] * n / 1000.0)


def test_followers_draw_their_ring_from_the_phase_their_last_loc_request_brought():
    env = samarl.make_env("4v2-calm", num_envs=2, seed=4, episode={"max_steps": 40})
    r = env.reset()
    for _ in range(3):
        r = env.step(_idle(r.obs))
    head = env.network.state.head[:, 0]
    b = torch.arange(2)
    before = env.worlds.ring_phase.clone()
    env.worlds.task_phase = env.worlds.task_phase + 1.0  # the heads turn every ring by 1 rad
    r = env.step(_idle(r.obs))  # t = 4 s: the heads act at once, the next Loc_Request is sent at 4.54 s
    turned = quantize_ring_phase(env.worlds.task_phase).gather(
        1, env.worlds.task_target
    )  # what the Loc_Request carries
    followers = torch.ones(2, 4, dtype=torch.bool)
    followers[b, head] = False
    assert torch.equal(env.worlds.ring_phase[b, head], turned[b, head])
    assert torch.equal(env.worlds.ring_phase[followers], before[followers])
    for _ in range(3):  # the Loc_Request (0.488 s) has ended everywhere by t = 6 s
        r = env.step(_idle(r.obs))
    assert torch.equal(env.worlds.ring_phase, turned)
    angle = env.worlds.ring_phase + 2 * math.pi * env.worlds.ring_slot / env.worlds.ring_group
    ring = env.ring_points() - env.worlds.track.x[..., :3]
    assert torch.allclose(
        ring[..., :2], env.cfg.reward.d_target_m * torch.stack([angle.cos(), angle.sin()], -1), atol=1e-4
    )


def test_a_failed_lc_auv_is_replaced_by_a_new_one_within_the_silence_it_waits():
    env = samarl.make_env(
        "12v4-calm", num_envs=3, seed=4, episode={"max_steps": 60, "failed_heads": 1, "fail_at_step": 10}
    )
    policy = ScriptedController.for_env(env)
    r = env.reset()
    heads, alive = [], []
    while not r.truncated.all():
        r = env.step(policy(r.obs))
        heads.append(r.info["roles"].clone().bool())
        alive.append(env.worlds.alive.clone())
    heads, alive = torch.stack(heads), torch.stack(alive)  # [T, B, N]
    first_heads = heads[9] & alive[9]
    lowest = first_heads.float().argmax(-1)  # the head of lowest index, the one the fault takes
    assert not alive[10, torch.arange(3), lowest].any()  # it died at step 11
    assert (alive[10].sum(-1) == env.n_agents - 1).all()  # and no one else
    live_heads = (heads & alive).sum(-1)  # [T, B]
    assert (live_heads[10] == env.n_clusters - 1).all()
    limit = 10 + int((env.network.silence_s + env.network.cycle) / env.dt)
    assert (live_heads[limit] == env.n_clusters).all()  # a new LC-AUV in that cluster


def test_failed_followers_are_drawn_among_the_followers_and_faults_are_bounded():
    env = samarl.make_env(
        "12v4-calm", num_envs=8, seed=2, episode={"max_steps": 30, "failed_followers": 3, "fail_at_step": 5}
    )
    policy = ScriptedController.for_env(env)
    r = env.reset()
    for _ in range(6):
        before = r.info.get("roles")
        r = env.step(policy(r.obs))
    died = ~env.worlds.alive
    assert (died.sum(-1) == 3).all()
    assert not (died & before.bool()).any()  # no LC-AUV among them
    assert len({tuple(row.tolist()) for row in died}) > 1  # drawn per world
    with pytest.raises(ConfigError, match="switch off 5 AUVs"):
        load_config("4v2-calm", {"episode.failed_heads": 2, "episode.failed_followers": 3})


def test_a_fault_share_strikes_some_worlds_and_spares_the_others_their_plan():
    episode = {"max_steps": 30, "failed_followers": 1, "fail_at_step": 5}
    every = samarl.make_env("4v2-calm", num_envs=64, seed=3, episode=episode)
    half = samarl.make_env("4v2-calm", num_envs=64, seed=3, episode={**episode, "fault_share": 0.5})
    for env in (every, half):
        env.reset()
        for _ in range(6):
            env.step(torch.zeros(64, 4, 3))
    assert (every.worlds.alive.sum(-1) == 3).all()
    struck = half.worlds.alive.sum(-1) == 3
    assert ((half.worlds.alive.sum(-1) == 4) | struck).all()  # one follower or none
    assert 10 < int(struck.sum()) < 54  # about half of 64 (binomial: outside 10..54 has odds under 1e-7)
    # A world spared has all four AUVs on the plan of a world without faults.
    clean = samarl.make_env("4v2-calm", num_envs=64, seed=3, episode={"max_steps": 30})
    clean.reset()
    for _ in range(6):
        clean.step(torch.zeros(64, 4, 3))
    spared = ~struck
    assert torch.equal(half.worlds.assignment[spared], clean.worlds.assignment[spared])
    with pytest.raises(ConfigError, match="fault_share"):
        load_config("4v2-calm", {"episode.fault_share": 1.5})
