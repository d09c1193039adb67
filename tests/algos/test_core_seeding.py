"""An algorithm's seed alone fixes its initial weights: not the thread count it was built with."""

import pytest
import torch

from samarl.algos.core.seeding import seeded_init
from samarl.algos.registry import ALGORITHMS, make_algorithm
from samarl.env.spec import EXTRAS, EnvSpec

SPEC = EnvSpec(n_agents=3, obs_dim=40, state_dim=70, act_dim=3, n_scenes=4, episode_limit=5, extras=tuple(EXTRAS))


def _tensors(value, prefix=""):
    """Every tensor in a nested state dict, by its path."""
    if isinstance(value, torch.Tensor):
        yield prefix, value
    elif isinstance(value, dict):
        for key, item in value.items():
            yield from _tensors(item, f"{prefix}/{key}")
    elif isinstance(value, (list, tuple)):
        for i, item in enumerate(value):
            yield from _tensors(item, f"{prefix}/{i}")


def _built_with(threads, name):
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        algo = make_algorithm(name, SPEC, seed=3)
        assert torch.get_num_threads() == threads  # building leaves the caller's thread count
        return dict(_tensors(algo.state_dict()))
    finally:
        torch.set_num_threads(before)


@pytest.mark.parametrize("name", sorted(ALGORITHMS))
def test_the_weights_do_not_depend_on_the_thread_count(name):
    one, two = _built_with(1, name), _built_with(2, name)
    assert one.keys() == two.keys() and one
    differ = [path for path in one if not torch.equal(one[path], two[path])]
    assert not differ, differ


def test_seeded_init_restores_the_generator_and_the_threads():
    torch.manual_seed(11)
    expected = torch.rand(3)
    torch.manual_seed(11)
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        with seeded_init(5):
            assert torch.get_num_threads() == 1
            inside = torch.rand(3)
        assert torch.get_num_threads() == 2
        assert torch.equal(torch.rand(3), expected)  # the caller's stream is untouched
        with seeded_init(5):
            assert torch.equal(torch.rand(3), inside)
    finally:
        torch.set_num_threads(before)
