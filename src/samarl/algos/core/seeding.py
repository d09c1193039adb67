"""Seeds and random-number-generator state.

Every random draw of an algorithm comes from its own `torch.Generator`; network initialisation
(which PyTorch draws from the global generator) runs inside `seeded_init`, which seeds the global
generator for the block and restores it afterwards, so building an algorithm never changes the
caller's random stream.
"""

from __future__ import annotations

import contextlib
import random
from typing import Any, Iterator

import numpy as np
import torch


def derive_seed(seed: int, *keys: int) -> int:
    """A 63-bit seed for a sub-stream (`keys` say which), independent of its neighbours.

    numpy's SeedSequence mixes (seed, *keys) so that seeds 0 and 1 of neighbouring runs do not
    share environments (seed + k would)."""
    return int(np.random.SeedSequence([seed, *keys]).generate_state(1, dtype=np.uint64)[0] >> 1)


def make_generator(seed: int, device: torch.device | str = "cpu") -> torch.Generator:
    gen = torch.Generator(device=torch.device(device))
    gen.manual_seed(seed)
    return gen


@contextlib.contextmanager
def seeded_init(seed: int) -> Iterator[None]:
    """Run a block (network construction) with the global torch generator seeded and one intra-op
    thread, then restore both.

    One thread because the QR factorisation behind orthogonal initialisation rounds differently
    with different thread counts (last bits of the weights, which a training run then amplifies).
    Without it the weights of a seed would depend on the machine's cores and on whether a
    `Trainer`, which sets the thread count, ran earlier in the process.
    """
    threads = torch.get_num_threads()
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        torch.set_num_threads(1)
        try:
            yield
        finally:
            torch.set_num_threads(threads)


def global_rng_state() -> dict[str, Any]:
    """The state of python's, numpy's and torch's global generators (for checkpoints)."""
    state: dict[str, Any] = {
        "python": random.getstate(),
        "numpy": np.random.get_state(),
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_global_rng_state(state: dict[str, Any]) -> None:
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])
