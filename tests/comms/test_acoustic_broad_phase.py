"""The broad phases of the transmission step (`samarl.comms.transmission`) give exactly what the
brute-force tests give."""

from __future__ import annotations

import pytest
import torch

import samarl
from samarl.comms import transmission

ALOHA = {"network": {"schedule": {"mac": "aloha"}}}
CLUTTER = {"world": {"obstacles": {"count_min": 8}}}  # enough obstacles that some interferers are shadowed


def brute_force_hits(net, obstacles, fb, fs, snd, occ, sender, active, pos_all, rx, dist, arrive, done, blocked):
    """Every packet against every partner slot of its band, in 3 cycles, at every receiver: [K, P', 3, R].
    Also returns how many overlapping pairs were silenced by an obstacle."""
    K, R = done.shape
    rid = torch.arange(R)
    ps = net.partners[fs]
    p_snd = sender[fb.unsqueeze(-1), ps]
    p_pos = pos_all[fb.unsqueeze(-1), p_snd]  # [K, P', 3]
    p_arrive = occ[fb.unsqueeze(-1), ps].unsqueeze(-1) + (torch.cdist(p_pos, rx) / net.sound_speed).unsqueeze(2)
    p_done = p_arrive + net.slot_airtime[ps][..., None, None]  # [K, P', 3, R]
    overlap = (
        (p_arrive < done.view(K, 1, 1, R))
        & (arrive.view(K, 1, 1, R) < p_done)
        & active[fb.unsqueeze(-1), ps][..., None, None]
        & (p_snd[..., None, None] != rid)
        & (occ[fb.unsqueeze(-1), ps] >= 0).unsqueeze(-1)
    )
    qk, qp, _, qr = overlap.nonzero(as_tuple=True)
    quiet = obstacles.select(fb[qk]).path_blocked_exact(p_pos[qk, qp].unsqueeze(1), rx[qk, qr].unsqueeze(1)).squeeze(1)
    hits = torch.zeros(K, R).index_put_((qk, qr), (~quiet).float(), accumulate=True)
    return hits, int(quiet.sum())


def brute_force_busy(net, fb, occ, arrive, done):
    K, R = done.shape
    own = net._build_own_slots()[fb]  # [K, R, J]
    own_start = occ[fb.view(K, 1, 1), own.clamp(min=0)]  # [K, R, J, 3]
    own_end = own_start + net.slot_airtime[own.clamp(min=0)].unsqueeze(-1)
    return (
        ((own_start < done.view(K, R, 1, 1)) & (arrive.view(K, R, 1, 1) < own_end) & (own >= 0).unsqueeze(-1))
        .flatten(2)
        .any(-1)
    )


@pytest.mark.parametrize("overrides", [{}, ALOHA], ids=["tdma", "aloha"])
def test_collisions_and_half_duplex_match_the_brute_force(monkeypatch, overrides):
    env = samarl.make_env("12v4-calm", num_envs=16, seed=5, **overrides, **CLUTTER)
    seen = {"calls": 0, "hits": 0, "quiet": 0, "busy": 0}
    collision_hits, receiver_busy = transmission.collision_hits, transmission.receiver_busy

    def checked_hits(self, *args):
        hits = collision_hits(self, *args)
        reference, quiet = brute_force_hits(self, *args)
        assert torch.equal(hits, reference)
        seen["calls"] += 1
        seen["hits"] += int(hits.sum())
        seen["quiet"] += quiet
        return hits

    def checked_busy(self, fb, occ, arrive, done):
        busy = receiver_busy(self, fb, occ, arrive, done)
        assert torch.equal(busy, brute_force_busy(self, fb, occ, arrive, done))
        seen["busy"] += int(busy.sum())
        return busy

    monkeypatch.setattr(transmission, "collision_hits", checked_hits)
    monkeypatch.setattr(transmission, "receiver_busy", checked_busy)
    env.reset()
    gen = torch.Generator().manual_seed(0)
    for _ in range(21):  # three beacon cycles
        env.step(torch.rand(16, env.n_agents, 3, generator=gen) * 2 - 1)
    assert seen["calls"] > 0 and seen["busy"] > 0
    if overrides:  # ALOHA: packets do collide, and some interferers are shadowed (not vacuous)
        assert seen["hits"] > 100 and seen["quiet"] > 0, seen


def test_the_own_slot_table_follows_the_heads():
    env = samarl.make_env("12v4-calm", num_envs=4, seed=1)
    env.reset()
    net = env.network
    first = net._own_slots()
    assert torch.equal(first, net._build_own_slots())
    net.state.head[0, 0] = int(net.members[0, 1])  # another head in cluster 0 of world 0
    second = net._own_slots()
    assert torch.equal(second, net._build_own_slots())
    assert not torch.equal(first, second)
