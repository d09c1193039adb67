"""Elementwise helpers and memory layouts for the simulation's hot paths.

On a CPU, torch's vectorised kernels cover float arithmetic over a contiguous innermost dim. A
comparison that writes a bool tensor, a bool tensor read by float arithmetic, `torch.where`,
`masked_fill` and `remainder` run element by element, two to thirty times slower per element,
and so does an operation whose innermost dim is short (3 components, K = 8 obstacles) and
broadcast. A step at B = 1024 runs thousands of operations, so here:

- masks that only weight or select numbers are float 0/1 tensors (`gt`, `lt`, ..., `select`);
- angles wrap by `floor` (`wrap_angle`);
- small vectors and matrices are worked on channel-first ([3, B, N], `channels_first`), and
  pairwise quantities batch-last ([K, P, B], `batch_last`), so the batch is the innermost dim.

Results leave a module in the usual [B, ...] shapes, as views or copies. On a GPU every variant
is fast and the helpers cost nothing extra.
"""

from __future__ import annotations

import functools
import math

import torch

TWO_PI = 2.0 * math.pi


@functools.lru_cache(maxsize=256)
def constant(values: tuple, dtype: torch.dtype | None, device: torch.device | str) -> torch.Tensor:
    """The tensor of the fixed (nested) tuple `values`, built once per (values, dtype, device) and
    then shared: read it, never write into it. A tensor made from Python numbers inside a step is
    a host-to-device copy at every call on a GPU."""
    return torch.tensor(values, dtype=dtype, device=device)


def _out(a: torch.Tensor, b: torch.Tensor | float) -> torch.Tensor:
    """An uninitialised float result of a's dtype for a comparison of `a` with `b`."""
    if not isinstance(b, torch.Tensor) or b.shape == a.shape:
        return torch.empty_like(a, memory_format=torch.contiguous_format)
    sa, sb = tuple(a.shape), tuple(b.shape)
    n = max(len(sa), len(sb))
    sa, sb = (1,) * (n - len(sa)) + sa, (1,) * (n - len(sb)) + sb
    return torch.empty([x if y == 1 else y for x, y in zip(sa, sb)], dtype=a.dtype, device=a.device)


def gt(a: torch.Tensor, b: torch.Tensor | float) -> torch.Tensor:
    """1.0 where a > b, else 0.0, in a's float dtype."""
    return torch.gt(a, b, out=_out(a, b))


def ge(a: torch.Tensor, b: torch.Tensor | float) -> torch.Tensor:
    """1.0 where a >= b, else 0.0."""
    return torch.ge(a, b, out=_out(a, b))


def lt(a: torch.Tensor, b: torch.Tensor | float) -> torch.Tensor:
    """1.0 where a < b, else 0.0."""
    return torch.lt(a, b, out=_out(a, b))


def le(a: torch.Tensor, b: torch.Tensor | float) -> torch.Tensor:
    """1.0 where a <= b, else 0.0."""
    return torch.le(a, b, out=_out(a, b))


def select(mask: torch.Tensor, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """`a` where the float `mask` is 1, `b` where it is 0: `torch.where` for finite a and b.

    `lerp(b, a, w)` is b + w (a - b) for w < 0.5 and a - (a - b)(1 - w) otherwise, so a weight of
    exactly 0 or 1 returns b or a bit for bit (an infinite operand would give NaN).
    """
    return torch.lerp(b, a, mask)


def as_float(mask: torch.Tensor, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """A bool mask as 0/1 floats (through uint8, which converts vectorised)."""
    return mask.view(torch.uint8).to(dtype) if mask.dtype == torch.bool else mask.to(dtype)


def wrap_angle(angle: torch.Tensor) -> torch.Tensor:
    """Angle wrapped into [-pi, pi): angle - 2 pi floor((angle + pi) / 2 pi)."""
    return torch.sub(angle, torch.floor((angle + math.pi) * (1.0 / TWO_PI)), alpha=TWO_PI)


def wrap_angle_(angle: torch.Tensor) -> torch.Tensor:
    """`wrap_angle` in place."""
    return angle.sub_(torch.floor((angle + math.pi) * (1.0 / TWO_PI)), alpha=TWO_PI)


def channels_first(t: torch.Tensor, k: int = 1) -> torch.Tensor:
    """A view of `t` with its last `k` dims moved to the front: [B, N, 3] -> [3, B, N], [B, N, 6, 6] -> [6, 6, B, N].

    Component-wise algebra on small vectors and matrices (a 3-vector, a 6 x 6 covariance) is
    fast on rows t[i] (t[i, j]) that are contiguous over the batch; `channels_last` of a
    channel-first result is the usual [..., C] view of the same memory.
    """
    d = t.dim()
    return t.permute(*range(d - k, d), *range(d - k))


def channels_last(t: torch.Tensor, k: int = 1) -> torch.Tensor:
    """The inverse of `channels_first`: [3, B, N] -> [B, N, 3] (a view)."""
    d = t.dim()
    return t.permute(*range(k, d), *range(k))


def reshape_batch(t: torch.Tensor, *batch: int, k: int = 1) -> torch.Tensor:
    """`t` [..., C] (k = 1) or [..., C, C] (k = 2) with its leading dims reshaped to `batch`,
    keeping a channel-first storage channel-first (a view where `reshape` would copy)."""
    return channels_last(channels_first(t, k).reshape(*t.shape[t.dim() - k :], *batch), k)


def reverse_dims(t: torch.Tensor) -> torch.Tensor:
    """`t` with the order of its dims reversed (a view; its own inverse): [B, P, K] <-> [K, P, B]."""
    return t.permute(tuple(range(t.dim() - 1, -1, -1)))  # a tuple: torch._dynamo mis-traces permute(*range)


def batch_last(t: torch.Tensor) -> torch.Tensor:
    """`reverse_dims(t)`, contiguous: [B, P, K] -> [K, P, B] (a copy unless t is already a
    `reverse_dims` view of such memory).

    With the batch innermost, an operation between per-point [1, P, B] and per-obstacle
    [K, 1, B] operands broadcasts only over outer dims and stays vectorised; with [B, P, 1] and
    [B, 1, K] operands the innermost loop would run over K alone.
    """
    return reverse_dims(t).contiguous()


def smallest_k(values: torch.Tensor, k: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The k smallest entries along dim 0 of `values` [J, ...], ascending, ties to the lower index:
    (values [k, ...], index [k, ...] long), 1 <= k <= J. Entries must stay below 1e36 in magnitude.

    k rounds of a minimum over dim 0 (vectorised over the other dims; `torch.topk` and a stable
    `torch.sort` along the short dim ran slower on the CPU in a trial that is not shipped); each round takes the first
    index at the minimum and lifts that entry out of reach (to 1e37, one `scatter_` on a copy).
    """
    J = values.shape[0]
    if not 1 <= k <= J:
        raise ValueError(f"smallest_k: k={k} must be between 1 and the {J} entries along dim 0")
    j = torch.arange(J, dtype=values.dtype, device=values.device).view(J, *([1] * (values.dim() - 1)))
    picked_values, picked = [], []
    for r in range(k):
        low = values.amin(dim=0)
        index = torch.add(j, gt(values, low), alpha=J).amin(dim=0).long()  # the first j at the minimum
        picked_values.append(low)
        picked.append(index)
        if r + 1 < k:
            values = (values.clone() if r == 0 else values).scatter_(0, index.unsqueeze(0), 1e37)
    return torch.stack(picked_values), torch.stack(picked)
