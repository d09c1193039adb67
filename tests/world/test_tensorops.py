"""The layout and selection helpers of the step's hot paths give what the plain torch calls give."""

import pytest
import torch

from samarl.world.tensorops import smallest_k


@pytest.mark.parametrize("k", [1, 4, 12])
def test_smallest_k_equals_the_first_k_of_a_stable_sort(k):
    gen = torch.Generator().manual_seed(5)
    values = torch.rand(12, 7, 33, generator=gen) * 1e4
    values[torch.rand(values.shape, generator=gen) < 0.3] = 1e30  # the "unknown" entries of the teammate pick
    values[5] = values[2]  # ties between whole rows ...
    values[:, :, :4] = torch.randint(0, 3, (12, 7, 4), generator=gen).float()  # ... and many equal values
    before = values.clone()
    low, index = smallest_k(values, k)
    ordered = torch.sort(values, dim=0, stable=True)
    assert torch.equal(low, ordered.values[:k])
    assert torch.equal(index, ordered.indices[:k])
    assert torch.equal(values, before)  # the input is left as it was


def test_smallest_k_refuses_more_than_there_are():
    with pytest.raises(ValueError, match="k=4 must be between 1 and the 3 entries"):
        smallest_k(torch.zeros(3, 2), 4)
