"""Batched fast path of the beacon quantisation: what a field looks like after `decode(encode(.))`.

The environment moves beacon contents as tensors ([B, N, ...]) instead of packing bytes; these
functions give it exactly the values the bit-exact codec would deliver, read from the same
`Field` specs (`samarl.comms.beacons`), so the two paths cannot drift apart (tests check equality).
The arithmetic is done in float64, as the codec does in Python, and cast back to the input dtype.
"""

from __future__ import annotations

import torch

from samarl.comms.beacons import (
    COARSE_POSITION,
    DETECTION_OFFSET3,
    ESTIMATE_AGE,
    EST_POSITION,
    EST_REWARD,
    EST_VELOCITY3,
    INSTANT_REWARD,
    POSITION,
    POSITION_STD,
    PROGRESS,
    RING_PHASE,
    TIMESTAMP,
    VELOCITY3,
    Field,
)
from samarl.world.tensorops import constant


def quantize(x: torch.Tensor, field: Field, name: str | None = None) -> torch.Tensor:
    """`(q + offset) * step` with `q = round(x / step) - offset`, elementwise; shape and dtype of `x`.

    A saturating field clamps q to [0, max_code], a wrapping one (an angle) takes q modulo
    2**bits; any other field raises ValueError naming the field (`name`, default the spec's
    name) when an element is out of range, and every field when one is not finite.
    """
    if field.step is None:
        raise ValueError(f"{field.name} is an integer field; integer tensors need no quantisation")
    label = name or field.name
    x64 = x.to(torch.float64)
    code = torch.round(x64 / field.step) - field.offset  # round half to even, as Python's round()
    bad = ~torch.isfinite(x64)
    if field.wrap:
        code = torch.remainder(code, field.top_code + 1)
    elif not field.saturate:
        bad = bad | (code < 0) | (code > field.top_code)
    if bool(bad.any()):
        first = x64[bad][0].item()
        raise ValueError(
            f"{label}={first} is outside the representable range [{field.lo:g}, {field.hi:g}] "
            f"{field.unit} ({int(bad.sum())} elements)"
        )
    code = code.clamp(0, field.top_code)
    return ((code + field.offset) * field.step).to(x.dtype)


def quantize_vector(x: torch.Tensor, fields: tuple[Field, ...], name: str) -> torch.Tensor:
    """x: [..., len(fields)], component k quantised with fields[k] (the values and errors of
    `quantize` on each component).

    Fields of one kind (real, neither wrapping nor differing in whether they saturate: every
    vector of the beacons) are quantised together, their steps, offsets and top codes broadcast
    along the last axis: a handful of operators instead of a handful per component, the same
    float64 arithmetic element by element, so the same values.
    """
    if x.shape[-1] != len(fields):
        raise ValueError(f"{name}: last axis has {x.shape[-1]} components, expected {len(fields)}")
    first = fields[0]
    if (
        first.step is None
        or first.wrap
        or any(f.step is None or f.wrap or f.saturate != first.saturate for f in fields)
    ):
        return torch.stack([quantize(x[..., k], f, f"{name}.{f.name}") for k, f in enumerate(fields)], dim=-1)
    step, offset, top = (
        constant(tuple(values), torch.float64, x.device)
        for values in ([f.step for f in fields], [float(f.offset) for f in fields], [float(f.top_code) for f in fields])
    )
    x64 = x.to(torch.float64)
    code = torch.round(x64 / step) - offset
    bad = ~torch.isfinite(x64)
    if not first.saturate:
        bad = bad | (code < 0) | (code > top)
    if bool(bad.any()):
        for k, f in enumerate(fields):  # raises naming the first component with a bad element
            quantize(x[..., k], f, f"{name}.{f.name}")
    code = torch.minimum(code.clamp_min(0), top)
    return ((code + offset) * step).to(x.dtype)


def quantize_auv_state(pos: torch.Tensor, vel: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """`AUV_state` of a Loc_Reply (and the head's own state in a Loc_Request). pos, vel: [..., 3]
    -> (pos_q, vel_q) [..., 3]."""
    return (
        quantize_vector(pos, POSITION, "auv_state.position"),
        quantize_vector(vel, VELOCITY3, "auv_state.velocity"),
    )


def quantize_target_estimate(
    pos: torch.Tensor, vel: torch.Tensor, position_std_m: torch.Tensor, age_s: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Fused estimate of a Loc_Request. pos, vel: [..., 3]; position_std_m, age_s: [...] (all saturate)."""
    return (
        quantize_vector(pos, EST_POSITION, "target_estimates.position"),
        quantize_vector(vel, EST_VELOCITY3, "target_estimates.velocity"),
        quantize(position_std_m, POSITION_STD),
        quantize(age_s, ESTIMATE_AGE),
    )


def quantize_ring_phase(phase_rad: torch.Tensor) -> torch.Tensor:
    """Ring phase of a Loc_Request's target estimate: bearing of slot 0, any real angle, wrapped
    to [-pi, pi) in steps of 2 pi / 1024. phase_rad: [...]."""
    return quantize(phase_rad, RING_PHASE)


def quantize_detection_offset(offset: torch.Tensor) -> torch.Tensor:
    """Own target detection of a Loc_Reply: target minus own position. offset: [..., 3], saturating."""
    return quantize_vector(offset, DETECTION_OFFSET3, "detection.relative_position")


def quantize_coarse_position(pos: torch.Tensor) -> torch.Tensor:
    """The USV's coarse target fix in a Glo_Request. pos: [..., 3], 1 m steps, saturating."""
    return quantize_vector(pos, COARSE_POSITION, "task_number.coarse_position")


def quantize_instant_reward(reward: torch.Tensor) -> torch.Tensor:
    """`Instant_reward` of a Loc_Reply. reward: [...], saturating."""
    return quantize(reward, INSTANT_REWARD)


def quantize_est_reward(reward: torch.Tensor) -> torch.Tensor:
    """`Est_reward` of a Glo_Reply. reward: [...], saturating."""
    return quantize(reward, EST_REWARD)


def quantize_progress(progress: torch.Tensor) -> torch.Tensor:
    """`Exe_progress` share of a Glo_Reply. progress: [...] in [0, 1]."""
    return quantize(progress, PROGRESS)


def quantize_timestamp(t_s: torch.Tensor) -> torch.Tensor:
    """Header timestamp (1 ms). t_s: [...] >= 0."""
    return quantize(t_s, TIMESTAMP)
