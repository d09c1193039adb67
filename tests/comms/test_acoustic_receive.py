"""`AcousticNetwork._receive` and the BPSK shortcut of `packet_success_probability` give exactly what
their straightforward formulations give."""

from __future__ import annotations

import math

import pytest
import torch

import samarl
from samarl.comms import channel as ch
from samarl.comms.acoustic import (
    _R_INFO,
    _R_POS,
    _R_TARGET,
    _R_VALID,
    _R_VEL,
    _R_Z,
    _T_EST,
    _T_GROUP,
    _T_PHASE,
    _T_SLOT,
    _T_TARGET,
    LOC_REPLY,
    LOC_REQUEST,
    AcousticNetwork,
)
from samarl.tensorstate import TensorState

ALOHA = {"network": {"schedule": {"mac": "aloha"}}}


def reference_receive(net, t, advance):
    """Every due reception from one `nonzero` of the whole [B, S, R] table, filtered by kind."""
    st, B, N, M = net.state, net.num_envs, net.n_agents, net.n_targets
    window = (st.buf_complete_s > (t - net.dt).view(B, 1, 1)) & (st.buf_complete_s <= t.view(B, 1, 1))
    db, ds, dr = (st.buf_delivered & window & advance.view(B, 1, 1)).nonzero(as_tuple=True)
    kind, dsnd, dstamp, dc = net.slot_kind[ds], st.buf_sender[db, ds], st.buf_send_s[db, ds], net.slot_cluster[ds]
    to_agent = dr < N

    m = ((kind == LOC_REQUEST) & to_agent & (net.node_cluster[dr] == dc)).nonzero(as_tuple=True)[0]
    b1, r1, s1 = db[m], dr[m], dsnd[m]
    row = st.buf_task[b1, dc[m], net.member_index[r1]]
    st.task_target[b1, r1] = row[:, _T_TARGET].long()
    st.task_slot[b1, r1] = row[:, _T_SLOT].long()
    st.task_group[b1, r1] = row[:, _T_GROUP].long()
    st.task_phase[b1, r1] = row[:, _T_PHASE]
    est = row[:, _T_EST].clone()
    est[:, 7] = est[:, 7] + (t[b1] - dstamp[m])
    st.task_est[b1, r1] = est
    st.known_head[b1, r1] = s1
    st.head_heard_s[b1, r1] = torch.where(s1 == st.head[b1, dc[m]], dstamp[m], st.head_heard_s[b1, r1])

    m = (((kind == LOC_REPLY) | (kind == LOC_REQUEST)) & to_agent).nonzero(as_tuple=True)[0]
    bn, rn, sn = db[m], dr[m], dsnd[m]
    st.nb_pos[bn, rn, sn] = st.buf_reply[bn, ds[m]][:, _R_POS]
    st.nb_vel[bn, rn, sn] = st.buf_reply[bn, ds[m]][:, _R_VEL]
    st.nb_stamp_s[bn, rn, sn] = dstamp[m]
    st.nb_known[bn, rn, sn] = True

    m = ((kind == LOC_REPLY) & to_agent).nonzero(as_tuple=True)[0]
    b2, r2, stamp2 = db[m], dr[m], dstamp[m]
    content = st.buf_reply[b2, ds[m]]
    det, target = content[:, _R_VALID] > 0.5, content[:, _R_TARGET].long()
    info_k, z = content[:, _R_INFO].unflatten(-1, (3, 3)), content[:, _R_Z]
    vec_k = (info_k @ z.unsqueeze(-1)).squeeze(-1)
    use = (det & (target == st.task_target[b2, r2])).float()
    info = torch.zeros(B, N, 3, 3).index_put_((b2, r2), info_k * use[:, None, None], accumulate=True)
    vec = torch.zeros(B, N, 3).index_put_((b2, r2), vec_k * use[:, None], accumulate=True)
    count = torch.zeros(B, N).index_put_((b2, r2), use, accumulate=True)
    w = det.float() * torch.diagonal(info_k, dim1=-2, dim2=-1).sum(-1) / 3.0
    key = (b2 * N + r2) * M + target
    w_sum = torch.zeros(B * N * M).index_add_(0, key, w)
    wz_sum = torch.zeros(B * N * M, 3).index_add_(0, key, w.unsqueeze(-1) * z)
    newest = torch.full((B * N * M,), -math.inf).scatter_reduce(0, key, torch.where(det, stamp2, -math.inf), "amax")
    got = (w_sum > 0).view(B, N, M)
    st.fix_pos = torch.where(
        got.unsqueeze(-1), (wz_sum / w_sum.clamp(min=1e-12).unsqueeze(-1)).view(B, N, M, 3), st.fix_pos
    )
    st.fix_var = torch.where(got, (1.0 / w_sum.clamp(min=1e-12)).view(B, N, M), st.fix_var)
    st.fix_stamp_s = torch.where(got, newest.view(B, N, M), st.fix_stamp_s)

    reception = torch.zeros(B, N, dtype=torch.bool)
    m = ((kind == LOC_REPLY) & (dr == st.head[db, dc])).nonzero(as_tuple=True)[0]
    reception[db[m], dsnd[m]] = True
    topology = torch.eye(N, dtype=torch.bool).repeat(B, 1, 1)
    m = (to_agent & (dsnd < N)).nonzero(as_tuple=True)[0]
    topology[db[m], dr[m], dsnd[m]] = True
    return topology, reception, info, vec, count > 0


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
