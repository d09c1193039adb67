"""The reward components on hand-built states, the approach shaping and the coordination range."""

import math

import torch

from samarl.env.config import RewardConfig
from samarl.env.reward import (
    approach_potential,
    approach_shaping,
    compute_reward,
    formation_reward,
    smoothness_reward,
    tracking_reward,
    velocity_reward,
)

CFG = RewardConfig()


def test_tracking_reward_is_one_on_the_ring_and_half_one_radius_off():
    d = torch.tensor([30.0, 60.0, 0.0])
    assert torch.allclose(tracking_reward(d, 30.0), torch.tensor([1.0, 0.5, 0.5]))


def _ring(n, radius=30.0):
    ang = torch.arange(n) * 2 * math.pi / n
    pos = torch.stack([radius * torch.cos(ang), radius * torch.sin(ang), torch.zeros(n)], -1).unsqueeze(0)
    pair = torch.cdist(pos, pos)
    eye = torch.eye(n, dtype=torch.bool).unsqueeze(0)
    return pair, ~eye


def test_formation_reward_is_zero_for_a_perfect_pair_and_triangle():
    for n in (2, 3):
        pair, mates = _ring(n)
        r = formation_reward(pair, mates, mates, torch.full((1, n), n), CFG)
        assert torch.allclose(r, torch.zeros(1, n), atol=1e-5)


def test_formation_reward_penalises_a_collapsed_formation_and_close_teammates():
    pair, mates = _ring(3, radius=3.0)  # sides of 5.2 m: far from d_form = 52 m and under d_auv = 10 m
    r = formation_reward(pair, mates, mates, torch.full((1, 3), 3), CFG)
    expected = (
        -(abs(3 * math.sqrt(3) - 60 * math.sin(math.pi / 3)) / (60 * math.sin(math.pi / 3))) - 2 * CFG.spacing_penalty
    )
    assert torch.allclose(r, torch.full((1, 3), expected), atol=1e-4)


def test_formation_reward_is_zero_for_a_lone_auv():
    pair = torch.zeros(1, 1, 1)
    none = torch.zeros(1, 1, 1, dtype=torch.bool)
    assert formation_reward(pair, none, none, torch.ones(1, 1, dtype=torch.long), CFG).item() == 0.0


def test_smoothness_is_minus_one_at_the_acceleration_limit():
    v0, v1 = torch.zeros(1, 1, 3), torch.tensor([[[1.0, 0.0, 0.0]]])
    assert torch.allclose(smoothness_reward(v1, v0, a_max=1.0, dt=1.0), torch.tensor([[-1.0]]))


def test_velocity_consistency_is_zero_when_matching_the_target():
    v = torch.tensor([[[0.5, 0.2, 0.0]]])
    assert velocity_reward(v, v, 2.5).item() == 0.0
    assert math.isclose(velocity_reward(v, torch.zeros_like(v), 2.5).item(), -v.norm().item() / 2.5, rel_tol=1e-6)


def test_split_sums_to_total_with_the_configured_weights():
    B, N = 2, 3
    g = torch.Generator().manual_seed(0)
    pair = torch.rand(B, N, N, generator=g) * 80
    mates = ~torch.eye(N, dtype=torch.bool).expand(B, N, N)
    r = compute_reward(
        dist_m=torch.rand(B, N, generator=g) * 100,
        approach_before_m=torch.rand(B, N, generator=g) * 100,
        approach_m=torch.rand(B, N, generator=g) * 100,
        pair_dist=pair,
        same_target=mates,
        teammates=mates,
        group_size=torch.full((B, N), N),
        vel=torch.rand(B, N, 3, generator=g),
        prev_vel=torch.rand(B, N, 3, generator=g),
        target_vel=torch.rand(B, N, 3, generator=g),
        collided=torch.tensor([[True, False, False], [False] * 3]),
        alive=torch.ones(B, N, dtype=torch.bool),
        cfg=CFG,
        v_max=2.5,
        a_max=1.0,
        dt=1.0,
    )
    c = r.components
    assert torch.allclose(r.scene, CFG.w_track * c["track"] + CFG.w_vel * c["vel"] + CFG.w_approach * c["approach"])
    assert torch.allclose(r.general, CFG.w_form * c["form"] + CFG.w_smooth * c["smooth"] + CFG.w_safety * c["safety"])
    assert torch.allclose(r.total, r.scene + r.general)
    assert c["safety"][0, 0] == -1.0 and c["safety"][0, 1] == 0.0


def _pair_inputs(dist_m, approach_before_m, approach_m, collided, alive):
    """compute_reward's inputs for one world of two teammates 5 m apart on one target, moving at
    1 m/s on every axis from rest, the target still (every argument but the reward's config)."""
    B, N = 1, 2
    mates = ~torch.eye(N, dtype=torch.bool).expand(B, N, N)
    return dict(
        dist_m=torch.tensor([dist_m]),
        approach_before_m=torch.tensor([approach_before_m]),
        approach_m=torch.tensor([approach_m]),
        pair_dist=torch.full((B, N, N), 5.0),
        same_target=mates,
        teammates=mates,
        group_size=torch.full((B, N), 2),
        vel=torch.ones(B, N, 3),
        prev_vel=torch.zeros(B, N, 3),
        target_vel=torch.zeros(B, N, 3),
        collided=torch.tensor([collided]),
        alive=torch.tensor([alive]),
        v_max=2.5,
        a_max=1.0,
        dt=1.0,
    )


def test_dead_auvs_get_no_reward():
    kwargs = _pair_inputs([10.0, 10.0], [22.0, 22.0], [20.0, 20.0], collided=[True, True], alive=[True, False])
    r = compute_reward(cfg=CFG, **kwargs)
    assert r.total[0, 1] == 0.0 and r.total[0, 0] != 0.0


def test_approach_shaping_is_the_discounted_change_of_the_potential_and_telescopes():
    cfg = RewardConfig(approach_gamma=0.9, approach_scale_m=10.0)
    assert approach_potential(torch.tensor(0.0), 10.0) == 0.0
    assert approach_potential(torch.tensor(100.0), 10.0) == -10.0
    # closing from 100 m to 90 m off: 0.9 * (-9) - (-10) = 1.9
    assert math.isclose(approach_shaping(torch.tensor(100.0), torch.tensor(90.0), cfg).item(), 1.9, rel_tol=1e-6)
    # Over a trajectory, sum_t gamma^t F_t = gamma^T Phi(s_T) - Phi(s_0) (Ng et al. 1999): what the
    # shaping adds to a return depends on the end points only, so it cannot change which policy is best.
    d = torch.tensor([170.0, 120.0, 60.0, 1.0, 1.0, 15.0])
    shaped = sum(0.9**t * approach_shaping(d[t], d[t + 1], cfg) for t in range(len(d) - 1))
    phi = lambda x: approach_potential(x, 10.0)  # noqa: E731
    assert math.isclose(shaped.item(), (0.9 ** (len(d) - 1) * phi(d[-1]) - phi(d[0])).item(), rel_tol=1e-5)


def test_velocity_and_formation_count_only_within_the_coordination_range():
    kwargs = _pair_inputs([40.0, 200.0], [10.0, 170.0], [10.0, 170.0], collided=[False, False], alive=[True, True])
    everywhere = compute_reward(cfg=CFG, **kwargs).components
    gated = compute_reward(cfg=RewardConfig(coordination_range_m=60.0), **kwargs).components
    for name in ("vel", "form"):
        assert everywhere[name][0, 1] < 0 and gated[name][0, 1] == 0.0  # 200 m away: not counted
        assert gated[name][0, 0] == everywhere[name][0, 0] < 0  # 40 m away: counted
    assert torch.equal(gated["smooth"], everywhere["smooth"]) and torch.equal(gated["track"], everywhere["track"])
