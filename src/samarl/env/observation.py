"""Layout of the local observation and of the global state (docs/environment.md: Perception).

The observation of AUV i is a flat vector of named segments, each divided by a fixed scale so
that typical values lie in about [-1, 1]. `ObservationLayout` is the single source of the
layout: the environment writes with it, the scripted controller and the docs read with it.
"""

from __future__ import annotations

import dataclasses

import torch

# Scales that turn metres and seconds into O(1) numbers.
DIST_SCALE_M = 100.0
CLEARANCE_SCALE_M = 50.0
AGE_SCALE_S = 10.0
STD_SCALE_M = 50.0
CURRENT_SCALE_M_S = 0.5
CLIP = 10.0


@dataclasses.dataclass(frozen=True)
class Segment:
    name: str
    size: int
    meaning: str


def observation_segments(k_neighbors: int) -> tuple[Segment, ...]:
    return (
        Segment("own_vel", 3, "own velocity over ground / v_max"),
        Segment("own_heading", 2, "cos, sin of yaw"),
        Segment("own_pitch", 1, "pitch / max pitch"),
        Segment("own_depth", 1, "depth / deepest seafloor"),
        Segment("own_altitude", 1, "height above the seafloor / 50 m (clipped at 2)"),
        Segment("own_position", 3, "x, y / half arena; z / deepest seafloor"),
        Segment("target_rel_pos", 3, "estimated target position - own, / 100 m"),
        Segment("target_rel_vel", 3, "estimated target velocity - own, / v_max"),
        Segment("target_age", 1, "age of the estimate / 10 s (clipped at 10)"),
        Segment("target_std", 1, "position std of the estimate / 50 m (clipped at 10)"),
        Segment("ring_slot_rel", 3, "own ring slot point - own position, / 100 m (from Local_task)"),
        Segment("ring_slot_angle", 2, "cos, sin of the slot's angle around the target"),
        Segment(
            "teammates",
            8 * k_neighbors,
            "K nearest teammates as last received: rel. position / 100 m, rel. velocity / v_max, age / 10 s, known",
        ),
        Segment("obstacle", 4, "unit vector to the nearest obstacle, clearance / 50 m (clipped at 2)"),
        Segment("wall", 2, "signed distance to the nearest x and y walls / 100 m (clipped at 2)"),
        Segment("current", 3, "local current estimate / 0.5 m/s"),
        Segment("last_action", 3, "previous action"),
    )


class ObservationLayout:
    """Offsets of the named segments in the flat observation vector."""

    def __init__(self, k_neighbors: int):
        self.k_neighbors = k_neighbors
        self.segments = observation_segments(k_neighbors)
        self.slices: dict[str, slice] = {}
        offset = 0
        for seg in self.segments:
            self.slices[seg.name] = slice(offset, offset + seg.size)
            offset += seg.size
        self.size = offset

    def get(self, obs: torch.Tensor, name: str) -> torch.Tensor:
        """The segment `name` of obs [..., O]."""
        return obs[..., self.slices[name]]

    def build(self, parts: dict[str, torch.Tensor | tuple[torch.Tensor, ...]]) -> torch.Tensor:
        """Concatenate named parts in layout order, clipped to ±CLIP: each [B, N, size], already
        scaled, or a tuple of [B, N, s] pieces whose sizes add up to the segment's."""
        missing = [s.name for s in self.segments if s.name not in parts]
        if missing:
            raise KeyError(f"observation parts missing: {missing}")
        pieces = []
        for s in self.segments:
            part = parts[s.name]
            pieces.extend(part if isinstance(part, tuple) else (part,))
        return torch.cat(pieces, dim=-1).clamp_(-CLIP, CLIP)

    def markdown_table(self) -> str:
        rows = ["| segment | size | meaning |", "|---|---|---|"]
        rows += [f"| `{s.name}` | {s.size} | {s.meaning} |" for s in self.segments]
        return "\n".join(rows)
