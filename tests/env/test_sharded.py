"""A batch split over worker processes (`make_env(..., workers=W)`) is, shard by shard, the
`TrackingEnv` of those worlds and that shard's seed, put back together in world order."""

from __future__ import annotations

import dataclasses

import pytest
import torch

import samarl
from samarl.env.seeding import independent_seeds
from samarl.env.sharded import ShardedEnv, shard_sizes

PRESET, B, W, SEED = "4v2-calm", 5, 2, 3
SHORT = {"episode.max_steps": 7}  # episodes end, and auto-reset, during the test


@pytest.fixture(scope="module")
def sharded():
    env = samarl.make_env(PRESET, num_envs=B, seed=SEED, autoreset=True, workers=W, overrides=SHORT)
    yield env
    env.close()


def _shards(seed: int):
    return [
        samarl.make_env(PRESET, num_envs=n, seed=s, autoreset=True, overrides=SHORT)
        for n, s in zip(shard_sizes(B, W), independent_seeds(seed, W))
    ]


def _assert_same(got, want, path="result"):
    if isinstance(want, dict):
        assert got.keys() == want.keys(), path
        for key in want:
            _assert_same(got[key], want[key], f"{path}.{key}")
    elif isinstance(want, torch.Tensor):
        assert torch.equal(got, want), path
    else:
        assert got == want, path


def _joined(results, starts):
    """What the sharded result should be: every per-world tensor concatenated, the episode
    summaries of the shards where an episode ended, their world indices shifted."""

    def join(values, key=None, offsets=starts):
        present = [(v, o) for v, o in zip(values, offsets) if v is not None]
        if key == "episode_env_ids":
            return torch.cat([v + o for v, o in present])
        if isinstance(present[0][0], dict):
            keys = list(dict.fromkeys(k for v, _ in present for k in v))
            return {k: join([v.get(k) for v, _ in present], k, [o for _, o in present]) for k in keys}
        return torch.cat([v for v, _ in present])

    out = {}
    for f in dataclasses.fields(results[0]):
        values = [getattr(r, f.name) for r in results]
        if f.name in ("final_obs", "final_state") and all(v is None for v in values):
            out[f.name] = None
        elif f.name in ("final_obs", "final_state"):
            base = "obs" if f.name == "final_obs" else "state"
            out[f.name] = torch.cat([v if v is not None else getattr(r, base) for v, r in zip(values, results)])
        else:
            out[f.name] = join(values, f.name)
    return out


def test_each_shard_is_the_environment_of_its_worlds_and_seed(sharded):
    assert isinstance(sharded, ShardedEnv) and sharded.sizes == [3, 2] and sharded.num_envs == B
    shards = _shards(11)
    starts = [0, 3]
    _assert_same(
        vars(sharded.reset(seed=11)),
        _joined([s.reset(seed=seed) for s, seed in zip(shards, independent_seeds(11, W))], starts),
    )
    gen = torch.Generator().manual_seed(0)
    ended = 0
    for _ in range(16):
        actions = torch.rand(B, sharded.n_agents, 3, generator=gen) * 2 - 1
        got = sharded.step(actions)
        _assert_same(vars(got), _joined([shards[0].step(actions[:3]), shards[1].step(actions[3:])], starts))
        ended += int(got.done.sum())
    assert ended >= B  # episodes ended and were reset in every world
    assert sharded.spec == shards[0].spec


def test_a_saved_state_continues_exactly(sharded):
    sharded.reset(seed=5)
    actions = torch.rand(4, B, sharded.n_agents, 3, generator=torch.Generator().manual_seed(1)) * 2 - 1
    sharded.step(actions[0])
    state = sharded.state_dict()
    first = [sharded.step(a) for a in actions[1:]]
    sharded.load_state_dict(state)
    again = [sharded.step(a) for a in actions[1:]]
    for a, b in zip(first, again):
        _assert_same(vars(b), vars(a))


def test_bad_input_is_refused_with_what_is_allowed(sharded):
    with pytest.raises(ValueError, match=r"actions must have shape \(5, 4, 3\)"):
        sharded.step(torch.zeros(B, 3, 3))
    with pytest.raises(ValueError, match="NaN or inf"):
        sharded.step(torch.full((B, sharded.n_agents, 3), float("nan")))
    with pytest.raises(ValueError, match="shards of sizes"):
        sharded.load_state_dict({"sizes": [4, 1], "shards": []})
    with pytest.raises(AttributeError, match="use workers=1"):
        sharded.worlds  # noqa: B018 - the world's internals live in the workers
    with pytest.raises(ValueError, match="workers=0 must be at least 1"):
        samarl.make_env(PRESET, num_envs=2, workers=0)
    with pytest.raises(ValueError, match="num_envs=2 is smaller than workers=3"):
        samarl.make_env(PRESET, num_envs=2, workers=3)
    with pytest.raises(ValueError, match="on a GPU use workers=1"):
        samarl.make_env(PRESET, num_envs=2, workers=2, device="cuda")


def test_a_failing_worker_is_named_and_the_others_stay_in_step(sharded):
    sharded.reset(seed=2)
    state = sharded.state_dict()
    state["shards"][1] = {}  # shard 1's worker cannot load this
    with pytest.raises(RuntimeError, match=r"shard 1 \(worlds 3\.\.4\) failed:(.|\n)*KeyError"):
        sharded.load_state_dict(state)
    result = sharded.step(torch.zeros(B, sharded.n_agents, 3))  # every pipe still answers in turn
    assert result.obs.shape == (B, sharded.n_agents, sharded.spec.obs_dim)


def test_a_closed_environment_says_so():
    env = samarl.make_env(PRESET, num_envs=2, seed=0, workers=2)
    env.reset()
    env.close()
    env.close()  # idempotent
    with pytest.raises(RuntimeError, match="closed"):
        env.step(torch.zeros(2, env.n_agents, 3))


def test_processes_that_block_at_once_give_the_same_results():
    kw = dict(num_envs=3, seed=1, autoreset=True, overrides=SHORT)
    polling, blocking = (samarl.make_env(PRESET, workers=2, worker_spin_s=s, **kw) for s in (None, 0.0))
    try:
        assert (polling.spin_s, blocking.spin_s) == (0.02, 0.0)
        _assert_same(vars(blocking.reset(seed=4)), vars(polling.reset(seed=4)))
        for a in torch.rand(3, 3, polling.n_agents, 3, generator=torch.Generator().manual_seed(2)) * 2 - 1:
            _assert_same(vars(blocking.step(a)), vars(polling.step(a)))
    finally:
        polling.close()
        blocking.close()
    with pytest.raises(ValueError, match="needs workers > 1"):
        samarl.make_env(PRESET, num_envs=2, worker_spin_s=0.0)
    with pytest.raises(ValueError, match="spin_s=-1.0"):
        samarl.make_env(PRESET, num_envs=2, workers=2, worker_spin_s=-1.0)


def test_a_fractional_batch_size_is_refused_before_any_worker_starts():
    with pytest.raises(ValueError, match=r"num_envs=2.5 must be a whole number of at least 1"):
        samarl.make_env(PRESET, num_envs=2.5, workers=2)
