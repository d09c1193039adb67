import torch

from samarl.world.auv import AUVState
from samarl.world.collisions import CollisionInfo, detect_collisions, resolve_collisions
from samarl.world.obstacles import Obstacles
from samarl.world.terrain import Terrain

ARENA = 600.0
R = 1.0


def _world() -> tuple[Obstacles, Terrain]:
    obstacles = Obstacles(
        center=torch.tensor([[[100.0, 100.0, -50.0], [-100.0, 0.0, -40.0]]]),
        radius=torch.tensor([[20.0, 15.0]]),
        is_cylinder=torch.tensor([[False, True]]),
        active=torch.tensor([[True, True]]),
    )
    terrain = Terrain(heights=torch.full((1, 5, 5), 140.0), size_m=ARENA)
    return obstacles, terrain


# One vehicle per cause, and one in open water.
POSITIONS = torch.tensor(
    [
        [
            [0.0, 0.0, -40.0],
            [1.2, 0.0, -40.0],  # hulls 1.2 m apart, radius 1 each
            [100.0, 110.0, -50.0],  # inside the sphere
            [-100.0, 10.0, -90.0],  # inside the cylinder, below its top
            [50.0, 50.0, -139.5],  # 0.5 m above the 140 m seafloor
            [305.0, 0.0, -40.0],  # beyond the east wall
            [0.0, -200.0, 3.0],  # above the surface
            [200.0, -200.0, -60.0],  # clear
        ]
    ]
)


def test_each_kind_of_collision_is_detected():
    obstacles, terrain = _world()
    info = detect_collisions(POSITIONS, R, obstacles, terrain, ARENA)
    assert info.auv[0].tolist() == [True, True, False, False, False, False, False, False]
    assert info.obstacle[0].tolist() == [False, False, True, True, False, False, False, False]
    assert info.seafloor[0].tolist() == [False, False, False, False, True, False, False, False]
    assert info.wall[0].tolist() == [False, False, False, False, False, True, True, False]
    assert info.any[0].tolist() == [True] * 7 + [False]


def test_dead_vehicles_do_not_collide():
    obstacles, terrain = _world()
    alive = torch.tensor([[False, True, False, True, True, True, True, True]])
    info = detect_collisions(POSITIONS, R, obstacles, terrain, ARENA, alive=alive)
    assert not info.auv.any()  # its partner is dead
    assert not info.obstacle[0, 2] and info.obstacle[0, 3]


def test_resolve_pushes_every_colliding_vehicle_back_into_free_water_and_stops_it():
    obstacles, terrain = _world()
    state = AUVState.at_rest(POSITIONS)
    state.surge[:] = 1.5
    state.vel_water[..., 0] = 1.5
    state.vel_ground[..., 0] = 1.7  # 0.2 m/s of current
    info = detect_collisions(state.pos, R, obstacles, terrain, ARENA)
    resolved = resolve_collisions(state, info, obstacles, terrain, ARENA)
    after = detect_collisions(resolved.pos, R, obstacles, terrain, ARENA)
    assert not after.any.any()
    assert (resolved.surge[info.any] == 0).all() and (resolved.surge[~info.any] == 1.5).all()
    assert torch.allclose(resolved.vel_ground[0, :7, 0], torch.full((7,), 0.2))
    assert torch.equal(resolved.pos[0, 7], POSITIONS[0, 7])
    moved = (resolved.pos - POSITIONS).norm(dim=-1)[0]
    assert moved[:7].max() < 25.0  # pushed to the nearest free point, not teleported


def test_pairwise_check_scales_to_many_vehicles_without_self_collision():
    obstacles, terrain = _world()
    pos = torch.zeros(1, 30, 3)
    pos[..., 0] = torch.arange(30.0) * 3.0 - 45.0
    pos[..., 2] = -20.0
    assert not detect_collisions(pos, R, obstacles, terrain, ARENA).auv.any()


def test_a_batch_resolves_each_world_as_if_it_were_alone():
    """Worlds with different kinds of contact (and one with none) side by side: each push runs
    only in the worlds with its kind of contact, and every world ends exactly as it would alone.
    The obstacles are active only in the obstacle world and the seafloor is shallow only in the
    seafloor world, so reading another world's obstacles or terrain would show."""
    obstacles, terrain = _world()
    kinds = [slice(7, 8), slice(0, 2), slice(2, 4), slice(4, 5), slice(5, 7)]  # none, hulls, obstacles, floor, walls
    pos = POSITIONS[0, 7].repeat(len(kinds), 8, 1)  # every vehicle clear ...
    pos[:, :, 0] += torch.arange(1.0, 9.0) * 5.0
    for world, kind in enumerate(kinds):
        pos[world, kind] = POSITIONS[0, kind]  # ... but for one kind of contact per world

    def batch(o):
        return type(o)(
            **{
                name: v.expand(len(kinds), *v.shape[1:]).clone() if isinstance(v, torch.Tensor) else v
                for name, v in vars(o).items()
            }
        )

    obstacles, terrain = batch(obstacles), batch(terrain)
    obstacles.active[[0, 1, 3, 4]] = False
    terrain.heights[[0, 1, 2, 4]] = 200.0
    state = AUVState.at_rest(pos)
    state.surge[:] = 1.5
    state.vel_water[..., 0] = 1.5
    state.vel_ground[..., 0] = 1.7
    info = detect_collisions(pos, R, obstacles, terrain, ARENA)
    assert info.any.any(-1).tolist() == [False, True, True, True, True]
    together = resolve_collisions(state, info, obstacles, terrain, ARENA)
    for world in range(len(kinds)):
        rows, one = slice(world, world + 1), torch.tensor([world])
        info_alone = CollisionInfo(info.auv[rows], info.obstacle[rows], info.seafloor[rows], info.wall[rows], R)
        alone = resolve_collisions(state.select(one), info_alone, obstacles.select(one), terrain.select(one), ARENA)
        assert not detect_collisions(alone.pos, R, obstacles.select(one), terrain.select(one), ARENA).any.any()
        for name in ("pos", "yaw", "surge", "vel_water", "vel_ground"):
            assert torch.equal(getattr(together, name)[world], getattr(alone, name)[0]), (world, name)
    assert torch.equal(together.pos[0], pos[0])  # the world without contact is untouched
