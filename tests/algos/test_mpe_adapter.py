"""The MPE2 simple_spread_v3 adapter agrees with PettingZoo stepped directly, and the installed
mpe2 steps the task of mpe2 1.1.1."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

pytest.importorskip("mpe2")

from samarl.env.mpe import make_mpe_env, simple_spread_module, to_mpe_action  # noqa: E402

from mpe_reference import episode  # noqa: E402  (beside this file: pytest puts its folder on sys.path)

REFERENCE = Path(__file__).parent / "data" / "simple_spread_v3_mpe2_1.1.1.json"


def _reference(seed_of_copy):
    ref = simple_spread_module().parallel_env(N=3, max_cycles=25, continuous_actions=True, local_ratio=0.5)
    obs, _ = ref.reset(seed=seed_of_copy)
    return ref, obs


def _copy_seed(seed, k):
    return int(np.random.SeedSequence([seed, k]).generate_state(1)[0])


def test_spec_matches_simple_spread():
    env = make_mpe_env("simple_spread_v3", num_envs=2, seed=0)
    assert (env.spec.n_agents, env.spec.obs_dim, env.spec.state_dim, env.spec.act_dim) == (3, 18, 54, 2)
    assert env.spec.n_scenes == 0 and env.spec.episode_limit == 25


def test_unknown_scenario_is_rejected():
    with pytest.raises(ValueError, match="simple_spread_v3"):
        make_mpe_env("simple_tag_v3")


def test_the_installed_mpe2_replays_the_episode_of_mpe2_1_1_1():
    """mpe2 1.2 renamed simple_spread_v3 to simple_spread_v4; whichever is installed must step the
    recorded simple_spread_v3 episode of mpe2 1.1.1 (observations, rewards, ends, final state)."""
    recorded = json.loads(REFERENCE.read_text())
    assert recorded["mpe2"] == "1.1.1" and recorded["module"] == "mpe2.simple_spread_v3"
    replayed = episode(simple_spread_module())
    assert len(replayed["steps"]) == len(recorded["steps"]) == 26  # reset and 25 cycles
    for got, want in zip(replayed["steps"], recorded["steps"]):
        assert got.keys() == want.keys()
        for key in got:
            np.testing.assert_allclose(
                np.asarray(got[key], dtype=float), np.asarray(want[key], dtype=float), rtol=0, atol=1e-6, err_msg=key
            )
    np.testing.assert_allclose(replayed["state"], recorded["state"], rtol=0, atol=1e-6)


def test_both_names_make_the_same_task():
    a = make_mpe_env("simple_spread_v3", num_envs=2, seed=3).reset().obs
    b = make_mpe_env("simple_spread_v4", num_envs=2, seed=3).reset().obs
    assert torch.equal(a, b)


def test_action_map_reproduces_the_requested_force():
    a = np.array([[0.3, -0.7], [-1.0, 1.0], [0.0, 0.0]], dtype=np.float32)
    m = to_mpe_action(a)
    assert m.min() >= 0.0 and m.max() <= 1.0
    assert np.allclose(m[:, 2] - m[:, 1], a[:, 0]) and np.allclose(m[:, 4] - m[:, 3], a[:, 1])
    assert np.all(m[:, 0] == 0)


def test_steps_and_rewards_match_direct_pettingzoo_stepping_across_episodes():
    env = make_mpe_env(num_envs=2, seed=11)
    result = env.reset()
    refs = [_reference(_copy_seed(11, k)) for k in range(2)]
    for k, (ref, obs) in enumerate(refs):
        assert np.array_equal(np.stack([obs[a] for a in ref.possible_agents]), result.obs[k].numpy())
        assert np.array_equal(ref.state(), result.state[k].numpy())  # state = mpe2's state()
    gen = torch.Generator().manual_seed(0)
    for _ in range(60):  # crosses two automatic resets
        actions = torch.rand(2, 3, 2, generator=gen) * 2 - 1
        result = env.step(actions)
        for k, (ref, _) in enumerate(refs):
            obs, rew, _, trunc, _ = ref.step(dict(zip(ref.possible_agents, to_mpe_action(actions[k].numpy()))))
            reward = np.array([rew[a] for a in ref.possible_agents])
            assert np.allclose(result.reward[k].numpy(), reward, atol=1e-5)
            assert np.allclose(
                (result.extras["reward_scene"] + result.extras["reward_general"])[k].numpy(), reward, atol=1e-5
            )
            last = np.stack([obs[a] for a in ref.possible_agents])
            ended = all(trunc.values())
            assert bool(result.truncated[k]) == ended
            if ended:
                assert np.array_equal(result.final_obs[k].numpy(), last)
                assert np.array_equal(result.final_state[k].numpy(), last.reshape(-1))
                obs, _ = ref.reset()
                last = np.stack([obs[a] for a in ref.possible_agents])
            assert np.array_equal(result.obs[k].numpy(), last)
    assert not result.terminated.any()


def test_reward_split_is_coverage_plus_collisions():
    env = make_mpe_env(num_envs=3, seed=2)
    env.reset()
    for _ in range(10):
        result = env.step(torch.zeros(3, 3, 2))
    world = env.envs[0].unwrapped.world
    coverage = -sum(min(np.linalg.norm(a.state.p_pos - lm.state.p_pos) for a in world.agents) for lm in world.landmarks)
    assert np.allclose(result.extras["reward_scene"][0].numpy(), 0.5 * coverage, atol=1e-5)  # shared by all agents
    assert set(np.unique(result.extras["reward_general"].numpy() / 0.5)) <= {0.0, -1.0, -2.0}  # -1 per colliding agent


def test_the_task_gives_its_reward_parts_and_no_network_or_scene_extras():
    env = make_mpe_env(num_envs=2, seed=0)
    first = env.reset()
    result = env.step(torch.zeros(2, 3, 2))
    assert env.spec.extras == ("reward_scene", "reward_general") and env.spec.n_scenes == 0
    assert set(first.extras) == set(result.extras) == set(env.spec.extras)


def test_an_algorithm_that_needs_an_extra_the_task_lacks_is_refused_by_name():
    from samarl.algos.core.base import OffPolicyAlgorithm
    from samarl.algos.registry import algorithm_class, algorithm_config

    env = make_mpe_env(num_envs=1, seed=0)

    class NeedsTopology(algorithm_class("maddpg")):
        needs_extras = ("topology",)

    assert issubclass(NeedsTopology, OffPolicyAlgorithm)
    with pytest.raises(ValueError, match="maddpg needs the environment's extras topology.*gives: reward_scene"):
        NeedsTopology(env.spec, algorithm_config("maddpg"))


def test_reset_with_a_seed_is_reproducible_and_different_seeds_differ():
    a = make_mpe_env(num_envs=2, seed=0).reset(seed=5).obs
    b = make_mpe_env(num_envs=2, seed=1).reset(seed=5).obs
    c = make_mpe_env(num_envs=2, seed=0).reset(seed=6).obs
    assert torch.equal(a, b) and not torch.equal(a, c)
    assert not torch.equal(a[0], a[1])  # copies get different seeds


def test_state_dict_continues_mid_episode_exactly():
    gen = torch.Generator().manual_seed(1)
    actions = [torch.rand(2, 3, 2, generator=gen) * 2 - 1 for _ in range(40)]
    env = make_mpe_env(num_envs=2, seed=4)
    env.reset()
    for a in actions[:13]:
        env.step(a)
    saved = env.state_dict()
    tail = [env.step(a) for a in actions[13:]]
    other = make_mpe_env(num_envs=2, seed=99)
    other.reset()
    other.load_state_dict(saved)
    for a, expected in zip(actions[13:], tail):
        got = other.step(a)
        assert torch.equal(got.obs, expected.obs) and torch.equal(got.reward, expected.reward)
        assert torch.equal(got.truncated, expected.truncated)


def test_random_policy_return_per_agent():
    """Uniform random actions in [-1, 1]^2: the baseline every learned policy must beat."""
    env = make_mpe_env(num_envs=8, seed=0)
    result = env.reset()
    gen = torch.Generator().manual_seed(0)
    total = torch.zeros(8)
    for _ in range(25):
        result = env.step(torch.rand(8, 3, 2, generator=gen) * 2 - 1)
        total += result.reward.mean(dim=1)
    assert result.truncated.all()
    assert -60.0 < total.mean().item() < -10.0
