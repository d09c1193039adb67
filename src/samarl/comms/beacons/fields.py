"""The beacons' constants, type codes and field specs: every field's bits, unit, range and what
happens out of range (see the package's docstring)."""

from __future__ import annotations

import dataclasses
import enum
import math
import operator
from dataclasses import dataclass
from typing import Any


PROTOCOL_VERSION = 1
USV_ADDRESS = 0
BROADCAST_ADDRESS = 511
CRC_BITS = 16


class BeaconDecodeError(ValueError):
    """Bytes that are not a valid beacon: truncated, corrupted, unknown type or version, out of range."""


class BeaconType(enum.IntEnum):
    """The header's type code; codes 0 and 5-15 are unassigned and rejected by `decode`."""

    GLO_REQUEST = 1
    GLO_REPLY = 2
    LOC_REQUEST = 3
    LOC_REPLY = 4


class MissionType(enum.IntEnum):
    """`Mission_type` of a Glo_Request."""

    SEARCH = 0
    TRACK = 1
    ENCIRCLE = 2
    RECALL = 3


class TaskPhase(enum.IntEnum):
    """Phase of one task in `Exe_progress`, in the words of the scenes of docs/environment.md: Scenes."""

    SEARCH = 0
    TRACK = 1
    ENCIRCLE = 2
    LOST = 3


def auv_address(auv_id: int) -> int:
    """Network address of AUV `auv_id` (0-based): the USV-GC is address 0, AUV i is i + 1."""
    return auv_id + 1


# ---------------------------------------------------------------------------------------------
# Field specs
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Field:
    """One quantised scalar: `bits` wide, integer codes 0..max_code.

    `step is None`: an unsigned integer sent as itself. Otherwise a real value x sent as
    ``round(x / step) - offset`` with ``offset = lo / step``. `saturate` says whether an
    out-of-range value is clamped (True) or rejected with a ValueError (False); `wrap` makes the
    field an angle whose ``2**bits`` codes cover one turn from `lo`, the code taken modulo
    ``2**bits``.
    """

    name: str
    bits: int
    unit: str = ""
    lo: float = 0.0
    step: float | None = None
    max_code: int | None = None
    saturate: bool = False
    wrap: bool = False
    meaning: str = ""

    def __post_init__(self) -> None:
        if self.max_code is not None and not 0 <= self.max_code < 2**self.bits:
            raise ValueError(f"field {self.name}: max_code {self.max_code} does not fit {self.bits} bits")
        if self.wrap and (self.step is None or self.max_code is not None or self.saturate):
            raise ValueError(
                f"field {self.name}: a wrapping field is real-valued, uses all its codes and does not saturate"
            )
        if self.step is not None and abs(self.lo / self.step - round(self.lo / self.step)) > 1e-9:
            raise ValueError(f"field {self.name}: lo={self.lo} must be a whole number of steps {self.step}")

    @property
    def offset(self) -> int:
        """lo in steps: a real field's code is round(x / step) - offset, its value (code + offset) * step.

        Working in whole steps keeps decoded values as close to k * step as a float can be.
        """
        return 0 if self.step is None else round(self.lo / self.step)

    @property
    def top_code(self) -> int:
        return (2**self.bits - 1) if self.max_code is None else self.max_code

    @property
    def hi(self) -> float:
        """Largest value the field can carry."""
        return self.top_code if self.step is None else (self.top_code + self.offset) * self.step

    def to_code(self, value: Any, path: str) -> int:
        """The code of `value`; ValueError naming `path` if it is not representable (and not saturating)."""
        if self.step is None:
            try:
                if isinstance(value, bool):
                    raise TypeError
                value = operator.index(value)
            except TypeError:
                raise ValueError(f"{path}: expected an integer, got {value!r}") from None
            if not 0 <= value <= self.top_code:
                raise ValueError(f"{path}={value} is outside the allowed range [0, {self.top_code}]")
            return int(value)
        try:
            x = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"{path}: expected a number, got {value!r}") from None
        if not math.isfinite(x):
            raise ValueError(f"{path}={x} is not finite")
        code = round(x / self.step) - self.offset  # round half to even, as torch.round in quantize.py
        if self.wrap:
            return code % (self.top_code + 1)
        if 0 <= code <= self.top_code:
            return code
        if self.saturate:
            return min(max(code, 0), self.top_code)
        raise ValueError(
            f"{path}={x}{' ' + self.unit if self.unit else ''} is outside the representable range "
            f"[{self.lo:g}, {self.hi:g}] "
            f"(step {self.step:g}, {self.bits} bits)"
        )

    def from_code(self, code: int, path: str) -> float | int:
        if code > self.top_code:
            raise BeaconDecodeError(f"{path}: code {code} is out of range (largest allowed {self.top_code})")
        return code if self.step is None else (code + self.offset) * self.step


# Shared field specs: the batched fast path (quantize.py) imports exactly these objects.
POSITION_XY = Field("xy", 16, "m", lo=-3276.8, step=0.1, meaning="horizontal coordinate (arena centre = 0)")
POSITION_Z = Field("z", 12, "m", lo=-400.0, step=0.1, meaning="vertical coordinate, z up, sea surface = 0")
VELOCITY = Field("v", 10, "m/s", lo=-5.12, step=0.01, meaning="velocity component over ground")
EST_POSITION_XY = dataclasses.replace(POSITION_XY, saturate=True)
EST_POSITION_Z = dataclasses.replace(POSITION_Z, saturate=True)
EST_VELOCITY = dataclasses.replace(VELOCITY, saturate=True)
DETECTION_OFFSET = Field(
    "offset", 13, "m", lo=-409.6, step=0.1, saturate=True, meaning="measured target position minus own position"
)
COARSE_XY = Field("xy", 13, "m", lo=-4096.0, step=1.0, saturate=True, meaning="USV's coarse target fix (+-50 m)")
COARSE_Z = Field("z", 9, "m", lo=-500.0, step=1.0, saturate=True, meaning="USV's coarse target fix")
POSITION_STD = Field("position_std_m", 8, "m", lo=0.0, step=0.25, saturate=True, meaning="1-sigma position uncertainty")
ESTIMATE_AGE = Field("age_s", 8, "s", lo=0.0, step=0.5, saturate=True, meaning="time since the last measurement")
INSTANT_REWARD = Field(
    "instant_reward", 12, "", lo=-32.0, step=1.0 / 64.0, saturate=True, meaning="the follower's reward this step"
)
EST_REWARD = Field(
    "est_reward", 16, "", lo=-1024.0, step=1.0 / 32.0, saturate=True, meaning="cluster's estimated return"
)
PROGRESS = Field("progress", 7, "", lo=0.0, step=0.01, max_code=100, meaning="share of the task done, 0..1")
# Ring phase: 2**10 codes per turn (0.35 deg), so at the default 30 m ring radius a slot point moves
# by at most 30 m * pi / 1024 = 0.09 m, below the 0.1 m step of the target estimate it is drawn around.
RING_PHASE = Field(
    "ring_phase_rad",
    10,
    "rad",
    lo=-math.pi,
    step=2.0 * math.pi / 1024,
    wrap=True,
    meaning="bearing of ring slot 0 from the target; slot k at phase + 2 pi k / n_j",
)
CONTROL_CYCLE = Field("control_cycle_s", 8, "s", lo=0.0, step=0.05, meaning="policy step the followers run at")
TIMESTAMP = Field("timestamp_s", 32, "s", lo=0.0, step=0.001, meaning="sender's mission clock, for synchronisation")

TARGET_ID = Field("target_id", 7, meaning="target index 0..127")
AUV_ID = Field("auv_id", 8, meaning="AUV index 0..255")
CLUSTER_ID = Field("cluster_id", 6, meaning="cluster index 0..63")
RING_SLOT = Field("ring_slot", 6, meaning="slot on the target's ring, 0..n_j - 1")

HEADER_VERSION = Field("version", 4, max_code=15, meaning=f"protocol version, must be {PROTOCOL_VERSION}")
HEADER_TYPE = Field("type", 4, meaning="beacon type code (BeaconType)")
HEADER_SOURCE = Field("source", 9, max_code=BROADCAST_ADDRESS - 1, meaning="sender address: 0 USV-GC, i+1 AUV i")
HEADER_DESTINATION = Field("destination", 9, meaning=f"receiver address, {BROADCAST_ADDRESS} = broadcast")
HEADER_SEQUENCE = Field("sequence", 8, meaning="per-sender counter, modulo 256")


def _xyz(fields_xy: Field, field_z: Field) -> tuple[Field, Field, Field]:
    return (
        dataclasses.replace(fields_xy, name="x"),
        dataclasses.replace(fields_xy, name="y"),
        dataclasses.replace(field_z, name="z"),
    )


POSITION = _xyz(POSITION_XY, POSITION_Z)
EST_POSITION = _xyz(EST_POSITION_XY, EST_POSITION_Z)
COARSE_POSITION = _xyz(COARSE_XY, COARSE_Z)
VELOCITY3 = tuple(dataclasses.replace(VELOCITY, name=n) for n in "xyz")
EST_VELOCITY3 = tuple(dataclasses.replace(EST_VELOCITY, name=n) for n in "xyz")
DETECTION_OFFSET3 = tuple(dataclasses.replace(DETECTION_OFFSET, name=n) for n in "xyz")
