"""`AcousticNetwork._receive` and the BPSK shortcut of `packet_success_probability` give exactly what
their straightforward formulations give (the reception's: `samarl.comms.reference`)."""

from __future__ import annotations

import math

import pytest
import torch

import samarl
from samarl.comms import channel as ch
from samarl.comms.acoustic import AcousticNetwork
from samarl.comms.packets import _R_INFO, _R_VALID, _R_Z
from samarl.comms.reference import reference_receive
from samarl.tensorstate import TensorState

ALOHA = {"network": {"schedule": {"mac": "aloha"}}}


def _same(a, b) -> bool:
    if isinstance(a, TensorState):
        return all(_same(getattr(a, f), getattr(b, f)) for f, _ in a._fields())
    if isinstance(a, tuple):
        return all(_same(x, y) for x, y in zip(a, b))
    if a is None or b is None:  # an optional state (the deaf spells of network.loss)
        return a is b
    return a.dtype == b.dtype and a.shape == b.shape and torch.equal(a.nan_to_num(7.5), b.nan_to_num(7.5))


@pytest.mark.parametrize("overrides", [{}, ALOHA], ids=["tdma", "aloha"])
@pytest.mark.parametrize("odd", [False, True], ids=["finite", "non-finite detections"])
def test_receive_matches_the_whole_table_formulation(monkeypatch, overrides, odd):
    env = samarl.make_env("12v4-calm", num_envs=16, seed=2, **overrides)
    receive = AcousticNetwork._receive
    gen = torch.Generator().manual_seed(1)
    seen = {"receptions": 0, "fused": 0, "fixes": 0, "non-finite": 0}

    def checked(self, t, advance):
        base, probe = self.state, self.state.clone()
        if odd:  # non-finite and huge values in some buffered detections, with and without a detection flag
            flat = probe.buf_reply.view(-1, probe.buf_reply.shape[-1])
            for value in (math.inf, -math.inf, math.nan, 3e38):
                rows = (torch.rand(flat.shape[0], generator=gen) < 0.03).nonzero().squeeze(-1)
                flat[rows, torch.randint(_R_INFO.start, _R_Z.stop, rows.shape, generator=gen)] = value
            flip = torch.rand(flat.shape[0], generator=gen) < 0.1
            flat[:, _R_VALID] = torch.where(flip, 1.0 - flat[:, _R_VALID], flat[:, _R_VALID])
        self.state = probe.clone()
        expected, expected_state = reference_receive(self, t, advance), self.state
        self.state = probe
        out = receive(self, t, advance)
        assert _same(out, expected) and _same(self.state, expected_state)
        seen["receptions"] += int(out[0].sum()) - out[0].shape[0] * out[0].shape[1]
        seen["fused"] += int(out[4].sum())
        seen["fixes"] += int(torch.isfinite(self.state.fix_stamp_s).sum())
        seen["non-finite"] += int((~torch.isfinite(out[2])).sum() + (~torch.isfinite(self.state.fix_pos)).sum())
        self.state = base  # the environment goes on with the real buffers
        return receive(self, t, advance)

    monkeypatch.setattr(AcousticNetwork, "_receive", checked)
    env.reset()
    for _ in range(21):  # three beacon cycles
        env.step(torch.rand(16, env.n_agents, 3, generator=gen) * 2 - 1)
    assert seen["receptions"] > 100 and seen["fused"] > 0 and seen["fixes"] > 0, seen
    assert (seen["non-finite"] > 0) == odd, seen


def test_bpsk_shortcut_gives_exactly_the_formula():
    gen = torch.Generator().manual_seed(3)
    cfg = samarl.make_env("12v4-calm", num_envs=1, seed=0).network.channel
    for n in (1, 31, 4099):
        ebn0 = torch.exp(torch.randn(n, 13, generator=gen) * 4)  # from deep fades to far past the shortcut
        ebn0.view(-1)[::97] = math.nan
        ebn0.view(-1)[1::89] = math.inf
        ebn0.view(-1)[2::83] = 0.0
        for bits in (1, 160, torch.randint(0, 5000, (n, 1), generator=gen), torch.tensor(10**6)):
            bits_t = torch.as_tensor(bits, dtype=torch.float32)
            expected = torch.exp(bits_t * torch.log1p(-ch.bit_error_rate(ebn0, "bpsk")))
            got = ch._bpsk_success(ebn0, bits_t)
            assert torch.equal(got.nan_to_num(7.5), expected.nan_to_num(7.5))
    d = torch.exp(torch.rand(500, 13, generator=gen) * 10)
    gain = torch.exp(torch.randn(500, 13, generator=gen) * 2)
    for bits in (200, torch.tensor(-3), torch.tensor(2e6)):  # negative and huge lengths: the general formula
        bits_t = torch.as_tensor(bits, dtype=torch.float32)
        expected = torch.exp(bits_t * torch.log1p(-ch.bit_error_rate(ch.effective_ebn0(d, cfg) * gain, "bpsk")))
        got = ch.packet_success_probability(d, bits, cfg, fading_gain=gain)
        assert torch.equal(got.nan_to_num(7.5), expected.nan_to_num(7.5))


def test_bpsk_shortcut_bounds_hold_on_samples_of_their_ranges():
    """The exhaustive float32 check behind `_bpsk_success`, on random samples of each range (a torch
    upgrade that changed erfc / log1p / exp there would show here)."""
    gen = torch.Generator().manual_seed(5)

    def floats_between(lo: float, hi: float, n: int = 1 << 20) -> torch.Tensor:
        a, b = (int(torch.tensor([v], dtype=torch.float32).view(torch.int32)) for v in (lo, hi))
        return torch.randint(a, b + 1, (n,), generator=gen, dtype=torch.int32).view(torch.float32)

    root = torch.cat([floats_between(ch._SURE_ROOT, 16.0), floats_between(16.0, 3e38), torch.tensor([math.inf])])
    assert bool((0.5 * torch.erfc(root) <= ch._SURE_BER).all())
    ber = torch.cat([floats_between(0.0, ch._SURE_BER), torch.tensor([0.0, ch._SURE_BER])])
    worst = torch.log1p(-ber).abs().max()
    assert worst <= 2 * ch._SURE_BER
    bound = float(torch.tensor(ch._SURE_BITS, dtype=torch.float32) * worst)
    x = torch.cat([floats_between(0.0, bound), torch.tensor([bound])])
    assert bool((torch.exp(-x) == 1.0).all()) and bool((torch.exp(x) == 1.0).all())
