"""Seeds for the parts of a batch that draw from generators of their own."""

from __future__ import annotations

import numpy as np


def independent_seeds(seed: int, n: int) -> list[int]:
    """n seeds from one: part k's is the first word of numpy's SeedSequence([seed, k]), so the
    parts' streams are independent and part k's does not depend on n."""
    return [int(np.random.SeedSequence([seed, k]).generate_state(1)[0]) for k in range(n)]
