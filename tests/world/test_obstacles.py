import pytest
import torch

from samarl.world.config import ArenaConfig, ObstacleConfig
from samarl.world.obstacles import Obstacles
from samarl.world.terrain import Terrain


def _one(center, radius, cylinder: bool) -> Obstacles:
    return Obstacles(
        center=torch.tensor([[center]], dtype=torch.float32),
        radius=torch.tensor([[radius]], dtype=torch.float32),
        is_cylinder=torch.tensor([[cylinder]]),
        active=torch.tensor([[True]]),
    )


def test_sphere_signed_distance_is_distance_to_its_surface():
    sphere = _one([10.0, 0.0, -50.0], 10.0, cylinder=False)
    pts = torch.tensor([[[30.0, 0.0, -50.0], [10.0, 0.0, -50.0], [10.0, 3.0, -46.0]]])
    sdf = sphere.signed_distance(pts)
    assert sdf.shape == (1, 3, 1)
    assert torch.allclose(sdf[0, :, 0], torch.tensor([10.0, -10.0, -5.0]))


def test_cylinder_signed_distance_beside_above_over_the_rim_and_inside():
    cyl = _one([0.0, 0.0, -30.0], 10.0, cylinder=True)  # top at z = -30, down to the seafloor
    pts = torch.tensor(
        [
            [
                [15.0, 0.0, -100.0],  # beside, far below the top: 5 m from the wall
                [0.0, 0.0, -20.0],  # above the axis: 10 m above the top
                [13.0, 0.0, -26.0],  # over the rim: 3 m out, 4 m up, 5 m from the edge
                [0.0, 2.0, -50.0],  # inside: 8 m to the wall, 20 m to the top
            ]
        ]
    )
    sdf = cyl.signed_distance(pts)[0, :, 0]
    assert torch.allclose(sdf, torch.tensor([5.0, 10.0, 5.0, -8.0]))


def test_inactive_obstacle_is_infinitely_far():
    obs = _one([0.0, 0.0, -30.0], 10.0, cylinder=False)
    obs.active[:] = False
    assert torch.isinf(obs.signed_distance(torch.zeros(1, 2, 3))).all()
    distance, direction = obs.nearest(torch.zeros(1, 2, 3))
    assert torch.isinf(distance).all() and (direction == 0).all()


def test_nearest_points_from_the_vehicle_towards_the_obstacle():
    obs = Obstacles(
        center=torch.tensor([[[50.0, 0.0, -40.0], [0.0, -20.0, -40.0]]]),
        radius=torch.tensor([[10.0, 5.0]]),
        is_cylinder=torch.tensor([[False, True]]),
        active=torch.tensor([[True, True]]),
    )
    distance, direction = obs.nearest(torch.tensor([[[0.0, 0.0, -60.0]]]))
    assert torch.allclose(distance, torch.tensor([[15.0]]))  # the cylinder wall, 20 - 5 m away
    assert torch.allclose(direction, torch.tensor([[[0.0, -1.0, 0.0]]]), atol=1e-6)


def test_segment_through_a_sphere_is_blocked_and_beside_it_is_not():
    sphere = _one([0.0, 0.0, -50.0], 10.0, cylinder=False)
    a = torch.tensor([[[-100.0, 0.0, -50.0], [-100.0, 15.0, -50.0]]])
    b = torch.tensor([[[100.0, 0.0, -50.0], [100.0, 15.0, -50.0], [-50.0, 0.0, -50.0]]])
    blocked = sphere.segment_blocked(a, b)
    assert blocked.shape == (1, 2, 3)
    assert blocked[0, 0, 0]  # straight through the centre
    assert not blocked[0, 1, 1]  # parallel, 15 m off the centre
    assert not blocked[0, 0, 2]  # stops 40 m short of the sphere


def test_segment_past_a_cylinder_is_blocked_below_its_top_only():
    cyl = _one([0.0, 0.0, -30.0], 10.0, cylinder=True)
    a = torch.tensor([[[-50.0, 0.0, -60.0], [-50.0, 0.0, -20.0], [-50.0, 0.0, -20.0]]])
    b = torch.tensor([[[50.0, 0.0, -60.0], [50.0, 0.0, -20.0], [50.0, 0.0, -60.0]]])
    blocked = torch.diagonal(cyl.segment_blocked(a, b), dim1=1, dim2=2)[0]
    # below the top: blocked; level above the top: clear; descending across it (z = -40 at x = 0): blocked
    assert blocked.tolist() == [True, False, True]


def test_descending_segment_that_clears_the_cylinder_top_is_not_blocked():
    cyl = _one([0.0, 0.0, -30.0], 10.0, cylinder=True)
    # From z = -10 to z = -45 over 200 m: at the far rim (x = 10) z = -29.25, above the top.
    a = torch.tensor([[[-100.0, 0.0, -10.0]]])
    b = torch.tensor([[[100.0, 0.0, -45.0]]])
    assert not cyl.segment_blocked(a, b)[0, 0, 0]
    assert cyl.segment_blocked(b, torch.tensor([[[0.0, 0.0, -80.0]]]))[0, 0, 0]


def test_sampled_obstacles_respect_count_radius_and_keep_out():
    cfg = ObstacleConfig()
    gen = torch.Generator().manual_seed(0)
    terrain = Terrain.sample(ArenaConfig(), 16, gen, "cpu")
    keep_out = torch.tensor([[[0.0, 0.0, -40.0], [150.0, 100.0, -50.0]]]).expand(16, 2, 3)
    obs = Obstacles.sample(cfg, terrain, 600.0, 16, gen, "cpu", keep_out=keep_out)
    count = obs.active.sum(dim=1)
    assert (count >= cfg.count_min).all() and (count <= cfg.count_max).all()
    r = obs.radius[obs.active]
    assert (r >= cfg.radius_min_m).all() and (r <= cfg.radius_max_m).all()
    assert obs.signed_distance(keep_out).amin() >= cfg.clearance_m
    assert (obs.center[..., :2].abs() + obs.radius[..., None] <= 300.0 + 1e-3).all()
    assert obs.is_cylinder[obs.active].any() and (~obs.is_cylinder[obs.active]).any()


def test_path_blocked_agrees_with_dense_sampling_of_the_signed_distance():
    from samarl.world.config import ArenaConfig, ObstacleConfig
    from samarl.world.obstacles import Obstacles
    from samarl.world.terrain import Terrain

    g = torch.Generator().manual_seed(3)
    terrain = Terrain.sample(ArenaConfig(size_m=300.0), 4, g, "cpu")
    obs = Obstacles.sample(ObstacleConfig(count_min=6, count_max=6), terrain, 300.0, 4, g, "cpu")
    a = (torch.rand(4, 200, 3, generator=g) - 0.5) * torch.tensor([300.0, 300.0, 0.0]) - torch.tensor(
        [0, 0, 1.0]
    ) * torch.rand(4, 200, 1, generator=g) * 110
    b = (torch.rand(4, 200, 3, generator=g) - 0.5) * torch.tensor([300.0, 300.0, 0.0]) - torch.tensor(
        [0, 0, 1.0]
    ) * torch.rand(4, 200, 1, generator=g) * 110
    t = torch.linspace(0, 1, 801).view(1, 1, -1, 1)
    pts = (a.unsqueeze(2) + t * (b - a).unsqueeze(2)).reshape(4, -1, 3)
    inside = (obs.signed_distance(pts).amin(-1) < 0).view(4, 200, 801).any(-1)
    blocked = obs.path_blocked(a, b)
    # Dense sampling can only miss grazing crossings shorter than one sample: allow a handful.
    assert (blocked & ~inside).sum() <= 3
    assert (inside & ~blocked).sum() == 0
    assert blocked.any() and (~blocked).any()


@pytest.mark.parametrize("one_start", [False, True], ids=["a start per segment", "one start per world"])
def test_the_broad_phase_of_path_blocked_gives_exactly_the_exhaustive_test(one_start):
    from samarl.world.obstacles import Obstacles

    gen = torch.Generator().manual_seed(9)
    B, P, K = 6, 400, 12
    obstacles = Obstacles(
        center=torch.rand(B, K, 3, generator=gen) * torch.tensor([600.0, 600.0, -100.0])
        - torch.tensor([300.0, 300.0, 20.0]),
        radius=15 + 25 * torch.rand(B, K, generator=gen),
        is_cylinder=torch.rand(B, K, generator=gen) < 0.5,
        active=torch.rand(B, K, generator=gen) < 0.8,
    )
    a = torch.rand(B, 1 if one_start else P, 3, generator=gen) * torch.tensor([600.0, 600.0, -150.0]) - torch.tensor(
        [300.0, 300.0, 0.0]
    )
    b = torch.rand(B, P, 3, generator=gen) * torch.tensor([600.0, 600.0, -150.0]) - torch.tensor([300.0, 300.0, 0.0])
    b[:, :20] = a.expand(B, P, 3)[:, :20] + torch.tensor([0.0, 0.0, -30.0])  # vertical paths
    exact = obstacles.path_blocked_exact(a.expand(B, P, 3), b)
    assert 0.05 < exact.float().mean() < 0.95
    assert torch.equal(obstacles.path_blocked(a, b), exact)
    assert torch.equal(obstacles.path_blocked(a.expand(B, P, 3), b), exact)
    assert obstacles.select(torch.arange(0)).path_blocked(a[:0], b[:0]).shape == (0, P)
