"""Exploration noise of the off-policy actors: white, or coloured with a spectrum 1/f^beta.

    beta = 0   white: an independent N(0, 1) draw every step (the default, as TD3 and SAC draw it)
    beta = 1   pink (Eberhard, Hollenstein, Pinneri, Martius, "Pink Noise Is All You Need:
               Colored Noise Exploration in Deep Reinforcement Learning", ICLR 2023)
    beta = 2   red, Brownian-like: close to the Ornstein-Uhlenbeck noise of DDPG (Lillicrap et al. 2016)

Why it is here: at the one-second control cycle of the tracking task one command is worth under
1 % of a state's value (docs/sa-marl-offpolicy.md), and a white perturbation of thrust or torque is
averaged away by the vehicle's inertia within seconds, so the replay holds little evidence of
what another command would have done. Coloured noise holds a deviation for tens of steps, long
enough to move the vehicle, while keeping the same variance per step.

How: each (world, agent, action dimension) draws, when its episode starts, a sequence of `horizon`
samples whose power spectral density is proportional to f^-beta (the frequencies below 1/horizon
flattened to it), scaled to unit variance, and plays it one step at a time; a world whose episode
ends (or that has played its whole sequence) draws a new one. With beta = 0 `sample` draws
`torch.randn` from the generator at every step, exactly what the actors did before this module.

Written here (one function and a small class) rather than taken from the `colorednoise` package: the draws
must come from the algorithm's torch generator (seeded, checkpointed) and restart per world.
"""

from __future__ import annotations

import math
from typing import Any

import torch


def powerlaw_noise(
    beta: float, horizon: int, shape: tuple[int, ...], generator: torch.Generator, device: torch.device
) -> torch.Tensor:
    """Unit-variance Gaussian sequences with PSD proportional to f^-beta: [horizon, *shape].

    The spectrum is drawn in the frequency domain (independent Gaussian real and imaginary parts,
    each scaled by f^(-beta/2)) and brought back by the inverse real FFT; the DC term and, for
    an even horizon, the Nyquist term are real, as the FFT of a real sequence requires."""
    freqs = torch.fft.rfftfreq(horizon, device=device).clamp(min=1.0 / horizon)  # [F]
    scale = freqs ** (-beta / 2.0)
    real = torch.randn((*shape, freqs.numel()), generator=generator, device=device) * scale
    imag = torch.randn((*shape, freqs.numel()), generator=generator, device=device) * scale
    imag[..., 0] = 0.0
    real[..., 0] *= math.sqrt(2.0)
    if horizon % 2 == 0:
        imag[..., -1] = 0.0
        real[..., -1] *= math.sqrt(2.0)
    # The standard deviation of each y_t: every bin between DC and Nyquist stands for a conjugate
    # pair (4 s^2 of variance), DC and an even horizon's Nyquist bin for one real term (2 s^2).
    variance = 4.0 * scale.pow(2)
    variance[0] /= 2.0
    if horizon % 2 == 0:
        variance[-1] /= 2.0
    sigma = variance.sum().sqrt() / horizon
    y = torch.fft.irfft(torch.complex(real, imag), n=horizon) / sigma  # [*shape, horizon]
    return y.movedim(-1, 0).contiguous()


class ActionNoise:
    """Unit-variance exploration noise eps [B, N, A]; the actor adds sigma * eps to its action
    (TD3-style) or uses eps in its reparameterised sample (SAC-style)."""

    def __init__(self, beta: float, horizon: int, generator: torch.Generator, device: torch.device) -> None:
        self.beta, self.horizon, self.generator, self.device = float(beta), int(horizon), generator, device
        self.sequences: torch.Tensor | None = None  # [T, B, N, A]
        self.position: torch.Tensor | None = None  # [B] long, the next step of each world's sequence

    def sample(self, shape: tuple[int, ...] | torch.Size) -> torch.Tensor:
        """The next eps for every world: [B, N, A]."""
        shape = tuple(shape)
        if self.beta == 0.0:
            return torch.randn(shape, generator=self.generator, device=self.device)
        if self.sequences is None or tuple(self.sequences.shape[1:]) != shape:
            # First call, or a batch of another size (a new run): every world starts afresh.
            self.sequences = powerlaw_noise(self.beta, self.horizon, shape, self.generator, self.device)
            self.position = torch.zeros(shape[0], dtype=torch.long, device=self.device)
        assert self.position is not None
        # A world that has played its whole sequence draws a new one now, not when it ends: an
        # episode of exactly `horizon` steps then redraws once, at its end (`episodes_ended`).
        self.redraw(self.position >= self.horizon)
        worlds = torch.arange(shape[0], device=self.device)
        eps = self.sequences[self.position, worlds]
        self.position += 1
        return eps

    def episodes_ended(self, done: torch.Tensor) -> None:
        """done [B] bool: those worlds start a new sequence at their next step."""
        if self.sequences is not None and done.shape[0] == self.sequences.shape[1]:
            self.redraw(done.to(self.device))

    def redraw(self, worlds: torch.Tensor) -> None:
        if self.sequences is None or self.position is None or not bool(worlds.any()):
            return
        rows = worlds.nonzero().squeeze(-1)
        shape = (rows.numel(), *self.sequences.shape[2:])
        self.sequences[:, rows] = powerlaw_noise(self.beta, self.horizon, shape, self.generator, self.device)
        self.position[rows] = 0

    def restart(self) -> None:
        """Worlds reset outside an episode end: forget the sequences."""
        self.sequences = self.position = None

    def state_dict(self) -> dict[str, Any]:
        # Copies: `sample` advances the positions in place.
        return {
            "sequences": None if self.sequences is None else self.sequences.clone(),
            "position": None if self.position is None else self.position.clone(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        sequences, position = state["sequences"], state["position"]
        self.sequences = None if sequences is None else sequences.to(self.device, copy=True)
        self.position = None if position is None else position.to(self.device, copy=True)
