"""The relational replay buffer: layout, circularity, episode ends, sampling, checkpoints."""

import pytest
import torch

from samarl.algos.core.replay import ReplayBuffer
from samarl.algos.core.synthetic import SyntheticEnv
from samarl.env.spec import EXTRAS, EnvSpec

SPEC = EnvSpec(n_agents=3, obs_dim=4, state_dim=5, act_dim=2, n_scenes=4, episode_limit=3, extras=tuple(EXTRAS))


def _fill(buffer, env, steps, seed=0):
    gen = torch.Generator().manual_seed(seed)
    before = env.reset()
    history = []
    for _ in range(steps):
        actions = torch.rand(env.num_envs, SPEC.n_agents, SPEC.act_dim, generator=gen)
        after = env.step(actions)
        buffer.add(before, actions, after)
        history.append((before, actions, after))
        before = after
    return history


def test_rows_hold_the_transition_fields_with_their_shapes():
    env = SyntheticEnv(SPEC, num_envs=2)
    buf = ReplayBuffer(SPEC, capacity=10, extras=SPEC.extras)
    ((before, actions, after),) = _fill(buf, env, 1)
    assert len(buf) == 2
    batch = buf.gather(torch.tensor([0, 1]))
    x = batch.extras
    assert torch.equal(batch.obs, before.obs) and torch.equal(batch.actions, actions)
    assert torch.equal(x["reward_scene"], after.extras["reward_scene"])
    assert torch.equal(x["scene"], before.extras["scene"])
    assert torch.equal(x["topology"], before.extras["topology"])
    assert torch.equal(x["reception"], before.extras["reception"])
    shapes = {name: tuple(getattr(batch, name).shape) for name in ("obs", "state", "actions", "reward", "next_obs")}
    shapes.update({name: tuple(value.shape) for name, value in x.items()})
    assert shapes == {
        "obs": (2, 3, 4),
        "state": (2, 5),
        "actions": (2, 3, 2),
        "reward": (2, 3),
        "next_obs": (2, 3, 4),
        "reward_scene": (2, 3),
        "reward_general": (2, 3),
        "scene": (2, 3),
        "topology": (2, 3, 3),
        "next_topology": (2, 3, 3),
        "reception": (2, 3),
        "next_reception": (2, 3),
    }
    assert x["scene"].dtype == torch.long and x["topology"].dtype == torch.bool


def test_a_buffer_keeps_only_the_extras_it_is_given():
    env = SyntheticEnv(SPEC, num_envs=2)
    bare, some = ReplayBuffer(SPEC, capacity=10), ReplayBuffer(SPEC, capacity=10, extras=("topology",))
    before = env.reset()
    actions = torch.zeros(2, 3, 2)
    after = env.step(actions)
    bare.add(before, actions, after)
    some.add(before, actions, after)
    assert bare.gather(torch.tensor([0])).extras == {}
    assert set(some.storage) - set(bare.storage) == {"topology", "next_topology"}
    assert set(some.gather(torch.tensor([0])).extras) == {"topology", "next_topology"}


def test_ended_episodes_store_the_final_observation_not_the_reset_one():
    env = SyntheticEnv(SPEC, num_envs=4, terminate_prob=0.3)
    buf = ReplayBuffer(SPEC, capacity=100, extras=SPEC.extras)
    history = _fill(buf, env, 6)
    n_done = 0
    for step, (before, _, after) in enumerate(history):
        batch = buf.gather(torch.arange(4) + 4 * step)
        done = after.done
        n_done += int(done.sum())
        assert torch.equal(batch.next_obs[done], after.final_obs[done])
        assert torch.equal(batch.next_obs[~done], after.obs[~done])
        assert torch.equal(batch.next_state[done], after.final_state[done])
        next_topology = batch.extras["next_topology"]
        assert torch.equal(next_topology[done], before.extras["topology"][done])
        assert torch.equal(next_topology[~done], after.extras["topology"][~done])
        assert torch.equal(batch.terminated, after.terminated) and torch.equal(batch.truncated, after.truncated)
    assert n_done > 0


def test_buffer_is_circular_and_keeps_the_newest_transitions():
    env = SyntheticEnv(SPEC, num_envs=3)
    buf = ReplayBuffer(SPEC, capacity=7)
    history = _fill(buf, env, 3)  # 9 rows into 7 slots
    assert len(buf) == 7 and buf.ptr == 2
    rows = torch.cat([h[1] for h in history])  # [9, N, A] in insertion order
    expected = {k % 7: rows[k] for k in range(9)}  # row k lands in slot k mod 7, later ones win
    for slot, value in expected.items():
        assert torch.equal(buf.storage["actions"][slot], value)


def test_uniform_sampling_is_reproducible_and_within_the_filled_rows():
    env = SyntheticEnv(SPEC, num_envs=2)
    buf = ReplayBuffer(SPEC, capacity=50)
    _fill(buf, env, 5)
    idx1 = buf.sample_indices(64, torch.Generator().manual_seed(3))
    idx2 = buf.sample_indices(64, torch.Generator().manual_seed(3))
    assert torch.equal(idx1, idx2) and idx1.max() < 10 and idx1.min() >= 0
    batch = buf.sample(16, torch.Generator().manual_seed(0))
    assert batch.obs.shape == (16, 3, 4) and batch.index.shape == (16,)


def test_weighted_sampling_draws_rows_in_proportion_to_their_weight():
    env = SyntheticEnv(SPEC, num_envs=2)
    buf = ReplayBuffer(SPEC, capacity=50)
    _fill(buf, env, 5)  # 10 rows
    weights = torch.zeros(10)
    weights[2], weights[7] = 1.0, 3.0
    idx = buf.sample_indices(4000, torch.Generator().manual_seed(0), weights)
    assert set(idx.tolist()) == {2, 7}
    assert abs((idx == 7).float().mean().item() - 0.75) < 0.03
    with pytest.raises(ValueError):
        buf.sample_indices(4, torch.Generator(), torch.ones(3))


def test_state_dict_round_trip_restores_rows_and_pointers():
    env = SyntheticEnv(SPEC, num_envs=3)
    buf = ReplayBuffer(SPEC, capacity=7)
    _fill(buf, env, 2)
    copy = ReplayBuffer(SPEC, capacity=7)
    copy.load_state_dict(buf.state_dict())
    assert (copy.ptr, copy.size) == (buf.ptr, buf.size)
    for name in buf.storage:
        assert torch.equal(copy.storage[name], buf.storage[name])
    with pytest.raises(ValueError):
        ReplayBuffer(SPEC, capacity=8).load_state_dict(buf.state_dict())


def test_sampling_an_empty_buffer_fails_clearly():
    with pytest.raises(RuntimeError, match="empty"):
        ReplayBuffer(SPEC, capacity=4).sample(2, torch.Generator())


@pytest.mark.parametrize(
    "n_step, capacity", [(1, 37), (3, 37), (1, 400)], ids=["1-step wrapped", "3-step wrapped", "1-step filling"]
)
def test_a_checkpoint_rebuilds_next_fields_from_later_rows_exactly_and_is_smaller(n_step, capacity):
    import samarl
    from samarl.algos.registry import make_algorithm

    env = samarl.make_env("4v2-calm", num_envs=4, seed=1, autoreset=True, episode={"max_steps": 9})
    algo = make_algorithm("samarl_offpolicy", env.spec, {"n_step": n_step, "buffer_size": capacity, "batch_size": 4})
    gen = torch.Generator().manual_seed(0)
    before = env.reset()
    for _ in range(30):
        actions = torch.rand(4, env.n_agents, 3, generator=gen) * 2 - 1
        after = env.step(actions)
        algo.record(before, actions, after)
        before = after
    buf = algo.buffer
    state = buf.state_dict()
    shared = state["next_from_later_row"]
    assert shared["stride"] == 4 * n_step
    kept = state["storage"]["next_obs"].shape[0]
    assert 0 < kept < 0.5 * len(buf)  # only episode ends and the newest rows keep their own next_obs
    assert state["storage"]["scene"].dtype == torch.int8 and state["storage"]["steps"].dtype == torch.int8
    assert "next_topology" in buf.storage  # an extra's next_ copy is rebuilt like next_obs
    copy = ReplayBuffer(env.spec, capacity=capacity, extras=algo.extras)
    copy.load_state_dict(state)
    assert (copy.ptr, copy.size) == (buf.ptr, buf.size)
    for name, t in buf.storage.items():
        assert t.dtype == copy.storage[name].dtype and torch.equal(t[: buf.size], copy.storage[name][: buf.size]), name
