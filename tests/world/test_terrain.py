import torch

from samarl.world.config import ArenaConfig
from samarl.world.terrain import Terrain


def _terrain(seed: int, **kw) -> Terrain:
    return Terrain.sample(ArenaConfig(**kw), 4, torch.Generator().manual_seed(seed), "cpu")


def test_depth_stays_within_configured_band():
    cfg = ArenaConfig()
    terrain = _terrain(0)
    xy = torch.rand(4, 500, 2, generator=torch.Generator().manual_seed(1)) * cfg.size_m - cfg.size_m / 2
    depth = terrain.depth_at(xy)
    assert depth.shape == (4, 500)
    assert depth.min() >= cfg.depth_min_m - 1e-4 and depth.max() <= cfg.depth_max_m + 1e-4
    assert abs(terrain.heights.amin() - cfg.depth_min_m) < 1e-4
    assert abs(terrain.heights.amax() - cfg.depth_max_m) < 1e-4


def test_same_seed_gives_same_terrain():
    assert torch.equal(_terrain(7).heights, _terrain(7).heights)


def test_different_seed_gives_different_terrain():
    assert (_terrain(7).heights - _terrain(8).heights).abs().max() > 1.0


def test_depth_at_interpolates_the_grid_bilinearly():
    heights = torch.tensor([[[100.0, 120.0], [140.0, 160.0]]])  # [1, 2, 2]: [x index, y index]
    terrain = Terrain(heights=heights, size_m=100.0)
    xy = torch.tensor([[[-50.0, -50.0], [50.0, -50.0], [-50.0, 50.0], [0.0, 0.0], [25.0, -50.0]]])
    expected = torch.tensor([[100.0, 140.0, 120.0, 130.0, 130.0]])
    assert torch.allclose(terrain.depth_at(xy), expected)
    assert torch.allclose(terrain.floor_z(xy), -expected)


def test_points_outside_the_arena_read_the_edge_depth():
    heights = torch.tensor([[[100.0, 120.0], [140.0, 160.0]]])
    terrain = Terrain(heights=heights, size_m=100.0)
    assert torch.allclose(terrain.depth_at(torch.tensor([[[-80.0, -90.0]]])), torch.tensor([[100.0]]))


def test_higher_smoothness_gives_gentler_slopes():
    def roughness(t: Terrain) -> float:
        return (t.heights[:, 1:, :] - t.heights[:, :-1, :]).abs().mean().item()

    assert roughness(_terrain(3, terrain_smoothness=4.0)) < roughness(_terrain(3, terrain_smoothness=1.0))


def test_depth_at_in_given_worlds_reads_those_worlds_height_maps():
    terrain = Terrain.sample(ArenaConfig(), 5, torch.Generator().manual_seed(3), "cpu")
    worlds = torch.tensor([4, 1, 1])
    xy = (torch.rand(3, 7, 2, generator=torch.Generator().manual_seed(4)) - 0.5) * terrain.size_m
    assert torch.equal(terrain.depth_at(xy, worlds), terrain.select(worlds).depth_at(xy))
    assert not torch.equal(terrain.depth_at(xy, worlds), terrain.select(torch.tensor([0, 2, 3])).depth_at(xy))
