"""The batched environment: shapes, auto-reset, faults, seeding, bad input, constant Python cost."""

import dataclasses

import pytest
import torch
from torch.overrides import TorchFunctionMode

import samarl
from samarl.env.scripted import ScriptedController
from samarl.env.state import EnvState, state_layout
from samarl.execution.flags import ErrorFlag
from samarl.env.spec import EXTRAS


@pytest.fixture(scope="module")
def env4():
    return samarl.make_env("4v2-calm", num_envs=3, seed=0)


def test_step_result_shapes(env4):
    r = env4.reset()
    B, N, D, S = 3, 4, env4.spec.obs_dim, env4.spec.state_dim
    assert r.obs.shape == (B, N, D) and r.state.shape == (B, S)
    r = env4.step(torch.zeros(B, N, 3))
    assert r.reward.shape == (B, N)
    assert (
        set(r.extras) == set(env4.spec.extras) == {"reward_scene", "reward_general", "scene", "topology", "reception"}
    )
    for name, value in r.extras.items():
        extra = EXTRAS[name]
        assert value.shape == (B, *extra.sizes(N)) and value.dtype == extra.dtype, name
    assert r.terminated.shape == r.truncated.shape == (B,)
    assert set(r.info["reward_components"]) == {"track", "form", "smooth", "vel", "safety", "approach"}
    assert r.info["error_flags"].dtype == torch.int32
    assert torch.isfinite(r.obs).all() and torch.isfinite(r.state).all()
    assert torch.allclose(r.reward, r.extras["reward_scene"] + r.extras["reward_general"])


def test_episode_truncates_at_max_steps_and_reports_metrics():
    env = samarl.make_env("4v2-calm", num_envs=2, seed=1, episode={"max_steps": 6})
    r = env.reset()
    for _ in range(5):
        r = env.step(torch.zeros(2, 4, 3))
        assert not r.truncated.any()
    r = env.step(torch.zeros(2, 4, 3))
    assert r.truncated.all()
    assert set(r.info["episode"]) >= {"accuracy", "coverage", "distance_error_m", "min_spacing_m", "collisions"}
    assert r.info["episode"]["length"].tolist() == [6.0, 6.0]


def test_autoreset_starts_a_new_episode_and_keeps_the_final_observation():
    env = samarl.make_env("4v2-calm", num_envs=2, seed=2, autoreset=True, episode={"max_steps": 3})
    env.reset()
    for _ in range(3):
        r = env.step(torch.zeros(2, 4, 3))
    assert r.truncated.all() and r.final_obs is not None
    assert not torch.equal(r.final_obs, r.obs)
    assert env.worlds.step_count.tolist() == [0, 0]


def test_scripted_controller_tracks_its_targets():
    env = samarl.make_env("4v2-calm", num_envs=4, seed=3, episode={"max_steps": 200})
    policy = ScriptedController.for_env(env)
    r = env.reset()
    while not r.truncated.all():
        r = env.step(policy(r.obs))
    assert r.info["episode"]["accuracy"].mean() > 0.6


def test_failed_auv_stops_is_flagged_and_leaves_the_task():
    env = samarl.make_env("4v2-calm", num_envs=1, seed=4)
    env.reset()
    env.fail_agents([0], [1])
    r = env.step(torch.ones(1, 4, 3))
    assert (r.obs[0, 1] == 0).all()
    assert r.info["error_flags"][0, 1] & int(ErrorFlag.FAULT)
    assert r.reward[0, 1] == 0
    live = env.worlds.assignment[0, [0, 2, 3]]
    assert sorted(torch.bincount(live, minlength=2).tolist()) == [1, 2]


def _episode(seed, steps=30):
    env = samarl.make_env("4v2-interfered", num_envs=2, seed=0)
    r = env.reset(seed=seed)
    gen = torch.Generator().manual_seed(99)
    out = [r.obs]
    for _ in range(steps):
        r = env.step(torch.rand(2, 4, 3, generator=gen) * 2 - 1)
        out.append(r.obs)
    return torch.stack(out)


def test_same_seed_gives_identical_episodes_and_different_seeds_differ():
    assert torch.equal(_episode(7), _episode(7))
    assert not torch.equal(_episode(7), _episode(8))


def test_bad_actions_are_rejected(env4):
    env4.reset()
    with pytest.raises(ValueError, match=r"actions must have shape \(3, 4, 3\)"):
        env4.step(torch.zeros(3, 4, 2))
    with pytest.raises(ValueError, match="NaN"):
        env4.step(torch.full((3, 4, 3), float("nan")))


def test_particle_dynamics_runs():
    env = samarl.make_env("4v2-calm", num_envs=2, seed=5, world={"auv": {"dynamics": "particle"}})
    r = env.reset()
    for _ in range(5):
        r = env.step(torch.ones(2, 4, 3) * 0.5)
    assert torch.isfinite(r.obs).all()
    assert (env.worlds.auv.vel_water.norm(dim=-1) <= env.v_max + 1e-4).all()


class _CountTorchCalls(TorchFunctionMode):
    def __init__(self):
        super().__init__()
        self.calls = 0

    def __torch_function__(self, func, types, args=(), kwargs=None):
        self.calls += 1
        return func(*args, **(kwargs or {}))


def _calls_per_step(preset):
    env = samarl.make_env(preset, num_envs=2, seed=0)
    env.reset()
    env.step(torch.zeros(2, env.n_agents, 3))
    with _CountTorchCalls() as counter:
        env.step(torch.zeros(2, env.n_agents, 3))  # step 2: no allocation period falls here
    return counter.calls


def test_python_cost_of_a_step_does_not_grow_with_the_number_of_agents():
    assert _calls_per_step("4v2-calm") == _calls_per_step("48v16-calm")


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_runs_on_cuda():
    # Past two re-plans of the task allocation (period 20 s) and an automatic reset: the first
    # re-plan after the launch is where a CPU tensor once met the batch (test_device_placement.py).
    env = samarl.make_env(
        "12v4-interfered", num_envs=8, device="cuda", seed=0, autoreset=True, episode={"max_steps": 45}
    )
    r = env.reset()
    ended = 0
    for _ in range(50):
        r = env.step(torch.rand(8, 12, 3, device="cuda") * 2 - 1)
        ended += "episode" in r.info
    assert r.obs.device.type == "cuda" and r.state.device.type == "cuda" and r.reward.device.type == "cuda"
    assert ended == 1


def test_state_dict_resumes_episodes_exactly():
    env = samarl.make_env("4v2-interfered", num_envs=2, seed=11, autoreset=True, episode={"max_steps": 8})
    env.reset()
    gen = torch.Generator().manual_seed(5)
    actions = [torch.rand(2, 4, 3, generator=gen) * 2 - 1 for _ in range(12)]
    for a in actions[:4]:
        env.step(a)
    saved = env.state_dict()
    first = [env.step(a).obs for a in actions[4:]]
    other = samarl.make_env("4v2-interfered", num_envs=2, seed=0, autoreset=True, episode={"max_steps": 8})
    other.load_state_dict(saved)
    second = [other.step(a).obs for a in actions[4:]]
    assert all(torch.equal(x, y) for x, y in zip(first, second))


def test_a_checkpoint_of_the_earlier_flat_layout_resumes_the_same_way():
    # Before EnvState, state_dict held each per-world field at its top level.
    env = samarl.make_env("4v2-calm", num_envs=2, seed=4, autoreset=True, episode={"max_steps": 6})
    env.reset()
    for _ in range(3):
        env.step(torch.full((2, 4, 3), 0.3))
    saved = env.state_dict()
    assert set(saved["worlds"]) == {f.name for f in dataclasses.fields(EnvState)}
    flat = {**{k: v for k, v in saved.items() if k != "worlds"}, **saved["worlds"]}
    runs = []
    for state in (saved, flat):
        other = samarl.make_env("4v2-calm", num_envs=2, seed=0, autoreset=True, episode={"max_steps": 6})
        other.load_state_dict(state)
        runs.append([other.step(torch.full((2, 4, 3), -0.2)) for _ in range(5)])  # across an auto-reset
    for a, b in zip(*runs):
        assert torch.equal(a.obs, b.obs) and torch.equal(a.state, b.state) and torch.equal(a.reward, b.reward)


def test_the_global_state_follows_its_layout():
    for preset in ("4v2-calm", "12v4-interfered"):
        env = samarl.make_env(preset, num_envs=2, seed=1)
        layout = state_layout(env.n_agents, env.n_targets, env.n_obstacles)
        assert [name for name, _ in layout] == ["auvs", "targets", "obstacles", "topology", "time"]
        assert env.reset().state.shape == (2, env.spec.state_dim) and env.spec.state_dim == sum(n for _, n in layout)


def test_a_state_loaded_twice_continues_the_same_way_twice():
    # Rollouts from one saved state (samarl.diagnostics.action_gap): stepping after a load must not
    # change the saved tensors, or the second load would start from where the first rollout ended.
    env = samarl.make_env("4v2-calm", num_envs=2, seed=3)
    env.reset()
    for _ in range(3):
        env.step(torch.full((2, 4, 3), 0.2))
    saved = env.state_dict()
    runs = []
    for _ in range(2):
        env.load_state_dict(saved)
        runs.append([env.step(torch.full((2, 4, 3), -0.4)) for _ in range(5)])
    for a, b in zip(*runs):
        assert torch.equal(a.obs, b.obs) and torch.equal(a.reward, b.reward)
    assert int(saved["worlds"]["step_count"][0]) == 3


def test_a_world_without_obstacles_steps():
    env = samarl.make_env("4v2-calm", num_envs=2, seed=6, world={"obstacles": {"count_min": 0, "count_max": 0}})
    r = env.reset()
    for _ in range(3):
        r = env.step(torch.ones(2, 4, 3) * 0.3)
    assert torch.isfinite(r.obs).all()


def test_teammate_features_read_shared_tables_as_their_materialised_copies():
    """The ideal network's neighbour tables are one row per world expanded over the receivers;
    the observation must see in them what the full [B, N, N] tables hold, and its first teammate
    is the nearest one."""
    import dataclasses

    env = samarl.make_env("6v3-calm", num_envs=3, seed=4, network={"kind": "ideal"})
    env.reset()
    for _ in range(3):
        env.step(torch.rand(3, env.n_agents, 3, generator=torch.Generator().manual_seed(5)) * 2 - 1)
    net = env.network.exchange(env._network_input())
    assert net.neighbor_pos.stride(1) == 0  # the shared form this test is about
    full = dataclasses.replace(
        net, neighbor_pos=net.neighbor_pos.contiguous(), neighbor_vel=net.neighbor_vel.contiguous()
    )
    mates = env.scenario.teammates(env, net)
    assert torch.equal(mates, env.scenario.teammates(env, full))
    # The nearest teammate of AUV 0 in world 1, by its relative position (the first 3 features).
    gaps = net.neighbor_pos[1, 0] - env.worlds.ego.pos[1, 0]
    gaps[0] = float("inf")  # not itself
    nearest = gaps.norm(dim=-1).argmin()
    assert torch.allclose(mates[1, 0, :3] * 100.0, gaps[nearest], atol=1e-4)


@pytest.mark.parametrize("num_envs", [0, -3, 2.5, True, "4"])
def test_a_batch_size_that_is_not_a_whole_number_of_at_least_one_is_refused(num_envs):
    with pytest.raises(ValueError, match=r"num_envs=.* must be a whole number of at least 1"):
        samarl.make_env("4v2-calm", num_envs=num_envs)


def test_a_numpy_integer_batch_size_is_a_batch_size():
    import numpy as np

    assert samarl.make_env("4v2-calm", num_envs=np.int64(3)).num_envs == 3


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has CUDA")
def test_cuda_without_a_cuda_device_names_the_device_and_the_way_out():
    with pytest.raises(ValueError, match=r"device='cuda': torch .* sees no CUDA device .* use device='cpu'"):
        samarl.make_env("4v2-calm", device="cuda")


def test_a_device_torch_does_not_know_is_named():
    with pytest.raises(ValueError, match=r"device='gpu' is not a torch device"):
        samarl.make_env("4v2-calm", device="gpu")


def test_a_scenario_subclass_changes_the_task_and_not_the_engine():
    from samarl.env.config import load_config
    from samarl.env.scenario import TrackingScenario
    from samarl.env.tracking_env import TrackingEnv

    class Doubled(TrackingScenario):
        def reward(self, env, geo, approach_before, collisions):
            r = super().reward(env, geo, approach_before, collisions)
            return dataclasses.replace(r, total=2 * r.total, scene=2 * r.scene, general=2 * r.general)

        def episode_ends(self, env, collisions):
            terminated, truncated = super().episode_ends(env, collisions)
            return terminated | (env.worlds.step_count >= 3), truncated

    class Counted(TrackingScenario):  # the allocation and its adoption are hooks a subclass overrides too
        calls = {"allocate": 0, "act_on": 0}

        def allocate(self, env, env_ids, force=False):
            self.calls["allocate"] += 1
            super().allocate(env, env_ids, force)

        def act_on(self, env, mask, *task, restart):
            self.calls["act_on"] += 1
            super().act_on(env, mask, *task, restart=restart)

    cfg = load_config("4v2-calm")
    counted = TrackingEnv(cfg, num_envs=2, seed=5, scenario=Counted(cfg))
    counted.reset(), counted.step(torch.zeros(2, 4, 3))
    assert Counted.calls["allocate"] >= 1 and Counted.calls["act_on"] >= 2  # the launch plan, the step's Local_task
    plain, doubled = TrackingEnv(cfg, num_envs=3, seed=5), TrackingEnv(cfg, num_envs=3, seed=5, scenario=Doubled(cfg))
    plain.reset(), doubled.reset()
    actions = torch.rand(3, 4, 3, generator=torch.Generator().manual_seed(1)) * 2 - 1
    for step in range(3):
        a, b = plain.step(actions), doubled.step(actions)
        assert torch.equal(b.reward, 2 * a.reward) and torch.equal(b.obs, a.obs)  # the engine unchanged
        assert bool(b.terminated.all()) == (step == 2) and not bool(a.terminated.any())


def test_make_env_takes_a_scenario_class_in_one_process_only():
    from samarl.env.scenario import TrackingScenario

    class Plain(TrackingScenario):
        pass

    env = samarl.make_env("4v2-calm", num_envs=2, seed=0, scenario=Plain)
    assert isinstance(env.scenario, Plain) and env.scenario.cfg is env.cfg
    with pytest.raises(ValueError, match="scenario= runs in one process"):
        samarl.make_env("4v2-calm", num_envs=2, scenario=Plain, workers=2)
