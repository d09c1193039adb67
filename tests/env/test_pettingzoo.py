"""The PettingZoo adapter passes PettingZoo's own API test and is reproducible over whole episodes."""

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import samarl
from samarl.env.config import preset_names


@pytest.mark.parametrize("preset", preset_names())
def test_parallel_api_test_passes(preset):
    env = samarl.make_parallel_env(preset, episode={"max_steps": 60})
    parallel_api_test(env, num_cycles=60)


def _whole_episode(seed):
    env = samarl.make_parallel_env("6v3-interfered", episode={"max_steps": 40})
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(0)
    trace = [np.stack([obs[a] for a in env.possible_agents])]
    while env.agents:
        actions = {a: rng.uniform(-1, 1, 3).astype(np.float32) for a in env.agents}
        obs, rew, term, trunc, _ = env.step(actions)
        trace.append(np.stack([obs[a] for a in env.possible_agents]))
        trace.append(np.array([[rew[a]] * obs[a].shape[0] for a in env.possible_agents], np.float32))
    return np.concatenate([t.ravel() for t in trace])


def test_same_seed_same_whole_episode_different_seed_differs():
    a, b, c = _whole_episode(3), _whole_episode(3), _whole_episode(4)
    assert np.array_equal(a, b)
    assert a.shape == c.shape and not np.array_equal(a, c)


def test_state_has_the_declared_shape():
    env = samarl.make_parallel_env("12v4-calm")
    env.reset(seed=0)
    assert env.state().shape == env.state_space.shape


def test_a_bad_action_names_the_agent_and_what_is_allowed():
    env = samarl.make_parallel_env("4v2-calm")
    env.reset(seed=0)
    actions = {a: np.zeros(3, np.float32) for a in env.agents}
    with pytest.raises(ValueError, match=r"the action of auv_1 must hold 3 values .*got shape \(2,\)"):
        env.step({**actions, "auv_1": np.zeros(2, np.float32)})
    with pytest.raises(ValueError, match=r"actions for unknown agents \['auv_9'\]"):
        env.step({**actions, "auv_9": np.zeros(3, np.float32)})


def test_a_misplaced_keyword_is_named_as_neither_parameter_nor_section():
    with pytest.raises(TypeError, match=r"unexpected keyword argument 'seed': .*configuration section \(episode, "):
        samarl.make_parallel_env("4v2-calm", seed=0)
    with pytest.raises(TypeError, match=r"unexpected keyword argument 'num_env'"):
        samarl.make_env("4v2-calm", num_env=3)
    assert samarl.make_env("4v2-calm", reward__w_track=2.0).cfg.reward.w_track == 2.0
