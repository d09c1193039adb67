"""The batched fast path gives exactly the values the bit-exact codec delivers."""

from __future__ import annotations

import pytest
import torch

from samarl.comms import beacons as bc
from samarl.comms import quantize as q

N = 64


def _uniform(gen: torch.Generator, lo: float, hi: float, *shape: int) -> torch.Tensor:
    return lo + (hi - lo) * torch.rand(*shape, generator=gen)


def _header(k: int) -> bc.Header:
    return bc.Header(source=bc.auv_address(k % 200), destination=bc.USV_ADDRESS, sequence=k % 256, timestamp_s=1.0)


def test_auv_state_reward_and_detection_equal_the_codec_round_trip():
    gen = torch.Generator().manual_seed(1)
    pos = torch.stack([_uniform(gen, -1000, 1000, N), _uniform(gen, -1000, 1000, N), _uniform(gen, -160, 0, N)], -1)
    vel = _uniform(gen, -3, 3, N, 3)
    reward = _uniform(gen, -40, 40, N)  # beyond +-32: saturates in both paths
    offset = _uniform(gen, -500, 500, N, 3)  # beyond +-409.6: saturates in both paths
    pos_q, vel_q = q.quantize_auv_state(pos, vel)
    reward_q, offset_q = q.quantize_instant_reward(reward), q.quantize_detection_offset(offset)
    for k in range(N):
        msg = bc.LocReply(
            _header(k),
            bc.AUVState(tuple(pos[k].tolist()), tuple(vel[k].tolist())),
            float(reward[k]),
            0,
            bc.TargetDetection(3, tuple(offset[k].tolist())),
        )
        out = bc.decode(bc.encode(msg))
        assert torch.equal(pos_q[k], torch.tensor(out.auv_state.position, dtype=torch.float32))
        assert torch.equal(vel_q[k], torch.tensor(out.auv_state.velocity, dtype=torch.float32))
        assert reward_q[k].item() == torch.tensor(out.instant_reward, dtype=torch.float32).item()
        assert torch.equal(offset_q[k], torch.tensor(out.detection.relative_position, dtype=torch.float32))


def test_loc_request_head_state_estimate_and_ring_phase_equal_the_codec_round_trip():
    gen = torch.Generator().manual_seed(2)
    pos = _uniform(gen, -3500, 3500, N, 3)
    vel = _uniform(gen, -6, 6, N, 3)
    std = _uniform(gen, 0, 80, N)
    age = _uniform(gen, 0, 200, N)
    phase = _uniform(gen, -10, 10, N)  # several turns either way: wraps in both paths
    phase[:4] = torch.tensor([-torch.pi, torch.pi, 0.0, 2 * torch.pi])  # the ends of the turn
    head_pos = torch.stack(
        [_uniform(gen, -1000, 1000, N), _uniform(gen, -1000, 1000, N), _uniform(gen, -160, 0, N)], -1
    )
    head_vel = _uniform(gen, -3, 3, N, 3)
    pos_q, vel_q, std_q, age_q = q.quantize_target_estimate(pos, vel, std, age)
    phase_q = q.quantize_ring_phase(phase)
    head_pos_q, head_vel_q = q.quantize_auv_state(head_pos, head_vel)
    for k in range(N):
        est = bc.TargetEstimate(
            0, tuple(pos[k].tolist()), tuple(vel[k].tolist()), float(std[k]), float(age[k]), float(phase[k])
        )
        head = bc.AUVState(tuple(head_pos[k].tolist()), tuple(head_vel[k].tolist()))
        msg = bc.decode(bc.encode(bc.LocRequest(_header(k), 0, 1.0, head, (bc.LocalTask(0, 0, 0),), (est,))))
        out = msg.target_estimates[0]
        assert torch.equal(pos_q[k], torch.tensor(out.position, dtype=torch.float32))
        assert torch.equal(vel_q[k], torch.tensor(out.velocity, dtype=torch.float32))
        assert std_q[k].item() == torch.tensor(out.position_std_m, dtype=torch.float32).item()
        assert age_q[k].item() == torch.tensor(out.age_s, dtype=torch.float32).item()
        assert phase_q[k].item() == torch.tensor(out.ring_phase_rad, dtype=torch.float32).item()
        assert torch.equal(head_pos_q[k], torch.tensor(msg.head_state.position, dtype=torch.float32))
        assert torch.equal(head_vel_q[k], torch.tensor(msg.head_state.velocity, dtype=torch.float32))


def test_ring_phase_is_the_same_angle_within_half_a_step():
    phase = torch.linspace(-20.0, 20.0, 4001, dtype=torch.float64)
    phase_q = q.quantize_ring_phase(phase)
    assert (phase_q >= -torch.pi).all() and (phase_q < torch.pi).all()
    off = torch.remainder(phase - phase_q + torch.pi, 2 * torch.pi) - torch.pi  # angle difference in [-pi, pi)
    assert off.abs().max() <= bc.RING_PHASE.step / 2 + 1e-9


def test_glo_fields_and_timestamp_equal_the_codec_round_trip():
    gen = torch.Generator().manual_seed(3)
    coarse = _uniform(gen, -1200, 1200, N, 3)
    est_reward = _uniform(gen, -1500, 1500, N)
    progress = _uniform(gen, 0, 1, N)
    stamp = _uniform(gen, 0, 5000, N).double()
    coarse_q, reward_q = q.quantize_coarse_position(coarse), q.quantize_est_reward(est_reward)
    progress_q, stamp_q = q.quantize_progress(progress), q.quantize_timestamp(stamp)
    constraints = bc.GlobalConstraints(600.0, 5.0, 160.0, 10.0)
    for k in range(N):
        header = bc.Header(0, bc.BROADCAST_ADDRESS, 0, float(stamp[k]))
        req = bc.decode(
            bc.encode(bc.GloRequest(header, 0, 1, constraints, (bc.TaskTarget(5, tuple(coarse[k].tolist())),)))
        )
        rep = bc.decode(
            bc.encode(
                bc.GloReply(
                    _header(k),
                    0,
                    bc.ClusterTopology((0,), (0,)),
                    (bc.TaskProgress(5, 1, float(progress[k])),),
                    float(est_reward[k]),
                )
            )
        )
        assert torch.equal(coarse_q[k], torch.tensor(req.task_number[0].coarse_position, dtype=torch.float32))
        assert stamp_q[k].item() == req.header.timestamp_s
        assert reward_q[k].item() == torch.tensor(rep.est_reward, dtype=torch.float32).item()
        assert progress_q[k].item() == torch.tensor(rep.exe_progress[0].progress, dtype=torch.float32).item()


def test_batched_path_keeps_shape_and_dtype():
    pos = torch.zeros(2, 5, 3, dtype=torch.float64)
    pos_q, vel_q = q.quantize_auv_state(pos, pos)
    assert pos_q.shape == (2, 5, 3) and pos_q.dtype == torch.float64 and vel_q.dtype == torch.float64


def test_batched_out_of_range_true_state_names_the_field():
    pos = torch.zeros(4, 3)
    pos[2, 1] = 4000.0
    with pytest.raises(ValueError, match=r"auv_state\.position\.y=4000"):
        q.quantize_auv_state(pos, torch.zeros(4, 3))


def test_batched_nan_is_rejected_even_where_the_field_saturates():
    with pytest.raises(ValueError, match="instant_reward=nan"):
        q.quantize_instant_reward(torch.tensor([0.0, float("nan")]))


def test_batched_infinite_phase_is_rejected_although_the_field_wraps():
    with pytest.raises(ValueError, match="ring_phase_rad=inf"):
        q.quantize_ring_phase(torch.tensor([0.0, float("inf")]))


def test_a_vector_error_names_the_first_bad_component_its_first_value_and_its_count():
    pos = torch.zeros(4, 3)
    pos[3, 1], pos[1, 2], pos[2, 2] = 5000.0, 20.0, 30.0  # y out of range once, z (to +9.5 m) twice
    with pytest.raises(ValueError, match=r"^auv_state\.position\.y=5000\.0 .* \(1 elements\)$"):
        q.quantize_auv_state(pos, torch.zeros(4, 3))
    pos[3, 1] = 0.0
    with pytest.raises(ValueError, match=r"^auv_state\.position\.z=20\.0 .* \(2 elements\)$"):
        q.quantize_auv_state(pos, torch.zeros(4, 3))


@pytest.mark.parametrize(
    "fields",
    [bc.POSITION, bc.VELOCITY3, bc.EST_POSITION, bc.EST_VELOCITY3, bc.DETECTION_OFFSET3, bc.COARSE_POSITION],
    ids=lambda fs: "-".join(f"{f.name}{f.bits}" for f in fs),
)
def test_a_vector_quantised_together_equals_its_components_one_by_one(fields):
    gen = torch.Generator().manual_seed(3)
    # Inside every component's range (for saturating fields twice as wide), the first 100 rows on
    # exact half steps, where rounding is decided by the last bit.
    wide = 2.0 if fields[0].saturate else 1.0
    x = torch.stack([_uniform(gen, wide * f.lo, wide * f.hi, 4000) for f in fields], -1).double()
    codes = torch.stack([torch.randint(0, f.top_code, (100,), generator=gen) for f in fields], -1)
    x[:100] = (codes + torch.tensor([f.offset + 0.5 for f in fields], dtype=torch.float64)) * torch.tensor(
        [f.step for f in fields], dtype=torch.float64
    )
    for dtype in (torch.float64, torch.float32):
        v = x.to(dtype)
        want = torch.stack([q.quantize(v[..., k], f) for k, f in enumerate(fields)], -1)
        assert torch.equal(q.quantize_vector(v, fields, "v"), want)
