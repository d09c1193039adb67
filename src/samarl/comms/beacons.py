"""The four beacons of the paper (docs/communication.md), bit-exact: field specs, encode, decode, bit counts.

Frame on the air: ``header | payload | zero padding to a byte boundary | CRC-16``, every field an
unsigned big-endian bit string, most significant bit first. The tables below (``Field`` objects in
``LAYOUTS``) are the single source of truth for the bit layout: `encode`, `decode`,
`bit_length`, the batched fast path in `samarl.comms.quantize` and the tables of
docs/communication.md are all read from them.

A real-valued field is sent as the integer code ``q = round(x / step) - lo / step`` (round half
to even; ``lo`` is a whole number of steps), ``0 <= q <= max_code``, and decoded as
``(q + lo / step) * step``, so a round trip is exact to ``step / 2``. What happens to a value
whose code falls outside ``[0, max_code]`` is part of the field's spec: a *true-state* field (own
position and velocity, ids, configuration values) raises a ``ValueError`` naming the field; an
*estimated or measured* field (target estimates, detections, uncertainties, ages, rewards)
saturates at the end of its range, because a filter estimate or a reward outlier is no reason to
stop a mission; an *angle* wraps (its code is taken modulo ``2**bits``, one turn), so a round
trip is exact to ``step / 2`` modulo a full turn.

`decode` raises `BeaconDecodeError` (a ``ValueError``) for anything malformed and nothing else.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import operator
from dataclasses import dataclass
from typing import Any, Iterator, Union

from samarl.comms.crc import crc16_ccitt_false
from samarl.execution.flags import ERROR_FLAG_BITS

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


# ---------------------------------------------------------------------------------------------
# Messages
# ---------------------------------------------------------------------------------------------

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class Header:
    """Common header; the version and type codes are added by `encode` from the message class."""

    source: int
    destination: int
    sequence: int
    timestamp_s: float


@dataclass(frozen=True)
class GlobalConstraints:
    """`Glo_con`: the global constraints every cluster obeys."""

    arena_size_m: float
    depth_min_m: float
    depth_max_m: float
    min_spacing_m: float


@dataclass(frozen=True)
class TaskTarget:
    """One entry of `Task_number`: a target given to the cluster, with the USV's coarse fix."""

    target_id: int
    coarse_position: Vec3


@dataclass(frozen=True)
class GloRequest:
    """USV-GC -> LC-AUV: `Mission_type`, `Glo_con`, `Task_number`."""

    header: Header
    cluster_id: int
    mission_type: int
    glo_con: GlobalConstraints
    task_number: tuple[TaskTarget, ...]

    def validate(self) -> None:
        _unique("GloRequest.task_number[].target_id", [t.target_id for t in self.task_number])
        if self.glo_con.depth_min_m > self.glo_con.depth_max_m:
            raise ValueError(
                f"GloRequest.glo_con: depth_min_m={self.glo_con.depth_min_m} > depth_max_m={self.glo_con.depth_max_m}"
            )


@dataclass(frozen=True)
class ClusterTopology:
    """`Cluster_topo`: member AUV ids and their adjacency.

    ``adjacency[i]`` is a bit mask over members: bit j set means member i received member j's
    last beacon. Only the n(n-1) off-diagonal bits are sent; the diagonal must be 0.
    """

    members: tuple[int, ...]
    adjacency: tuple[int, ...]


@dataclass(frozen=True)
class TaskProgress:
    """One entry of `Exe_progress`."""

    target_id: int
    phase: int
    progress: float


@dataclass(frozen=True)
class GloReply:
    """LC-AUV -> USV-GC: `Cluster_topo`, `Exe_progress` (per task), `Est_reward`."""

    header: Header
    cluster_id: int
    cluster_topo: ClusterTopology
    exe_progress: tuple[TaskProgress, ...]
    est_reward: float

    def validate(self) -> None:
        members = self.cluster_topo.members
        _unique("GloReply.cluster_topo.members", members)
        _unique("GloReply.exe_progress[].target_id", [p.target_id for p in self.exe_progress])
        rows = self.cluster_topo.adjacency
        if len(rows) != len(members):
            raise ValueError(f"GloReply.cluster_topo.adjacency has {len(rows)} rows for {len(members)} members")
        for i, row in enumerate(rows):
            if isinstance(row, bool) or not isinstance(row, int) or not 0 <= row < 2 ** len(members):
                raise ValueError(f"GloReply.cluster_topo.adjacency[{i}]={row!r} is not a {len(members)}-bit mask")
            if (row >> i) & 1:
                raise ValueError(f"GloReply.cluster_topo.adjacency[{i}] has its diagonal bit set")


@dataclass(frozen=True)
class LocalTask:
    """One entry of `Local_task`: an AUV's target and its slot on the target's ring."""

    auv_id: int
    target_id: int
    ring_slot: int


@dataclass(frozen=True)
class TargetEstimate:
    """The cluster head's fused estimate of one target, sent once however many AUVs track it, and
    the phase of the target's ring in the head's plan (the bearing of ring slot 0 from the target;
    slot k of n_j sits at ``ring_phase_rad + 2 pi k / n_j``)."""

    target_id: int
    position: Vec3
    velocity: Vec3
    position_std_m: float
    age_s: float
    ring_phase_rad: float


@dataclass(frozen=True)
class LocRequest:
    """LC-AUV -> followers (broadcast): `Local_task` (assignments + fused estimates with their ring
    phase), `Control_cycle`, and the head's own `AUV_state` (`head_state`: the LC-AUV sends no
    Loc_Reply, so this is the only beacon that tells its followers where their head is)."""

    header: Header
    cluster_id: int
    control_cycle_s: float
    head_state: AUVState
    local_task: tuple[LocalTask, ...]
    target_estimates: tuple[TargetEstimate, ...]

    def validate(self) -> None:
        _unique("LocRequest.local_task[].auv_id", [t.auv_id for t in self.local_task])
        _unique("LocRequest.target_estimates[].target_id", [e.target_id for e in self.target_estimates])
        estimated = {e.target_id for e in self.target_estimates}
        slots: dict[int, list[int]] = {}
        for t in self.local_task:
            if t.target_id not in estimated:
                raise ValueError(
                    f"LocRequest.local_task: AUV {t.auv_id} is given target {t.target_id}, "
                    "which has no entry in target_estimates"
                )
            slots.setdefault(t.target_id, []).append(t.ring_slot)
        for target, s in slots.items():
            if sorted(s) != list(range(len(s))):
                raise ValueError(
                    f"LocRequest.local_task: ring slots of target {target} are {sorted(s)}; "
                    f"the {len(s)} AUVs on it need slots 0..{len(s) - 1}, each once"
                )


@dataclass(frozen=True)
class AUVState:
    """`AUV_state`: own position and velocity over ground."""

    position: Vec3
    velocity: Vec3


@dataclass(frozen=True)
class TargetDetection:
    """The follower's own detection of its target; its presence in the Loc_Reply is the valid bit.

    `relative_position` is the measured target position minus the sender's own position (world
    axes). Sent relative, not absolute, so that a receiver that knows the sonar's noise model can
    rebuild the measurement covariance from it (range, bearing, elevation are functions of it).
    """

    target_id: int
    relative_position: Vec3


@dataclass(frozen=True)
class LocReply:
    """Follower -> LC-AUV (overheard by all): `AUV_state`, `Instant_reward`, `Error_flag`, own detection."""

    header: Header
    auv_state: AUVState
    instant_reward: float
    error_flag: int  # ErrorFlag bits
    detection: TargetDetection | None

    def validate(self) -> None:
        return None


Beacon = Union[GloRequest, GloReply, LocRequest, LocReply]


def _unique(path: str, values) -> None:
    values = list(values)
    if len(set(values)) != len(values):
        raise ValueError(f"{path} has repeated entries: {values}")


# ---------------------------------------------------------------------------------------------
# Layouts: the order of the bits, one node per field or group
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Scalar:
    attr: str
    field: Field


@dataclass(frozen=True)
class Vector:
    """A tuple of scalars (a 3-D position or velocity)."""

    attr: str
    fields: tuple[Field, ...]


@dataclass(frozen=True)
class Struct:
    attr: str
    cls: type
    items: tuple


@dataclass(frozen=True)
class Repeated:
    """A list with an explicit count; `count_name` is its keyword in `bit_length`."""

    attr: str
    count: Field
    count_name: str
    cls: type
    items: tuple


@dataclass(frozen=True)
class Present:
    """An optional group behind a 1-bit presence (valid) flag; `count_name` as in `bit_length`."""

    attr: str
    count_name: str
    cls: type
    items: tuple


@dataclass(frozen=True)
class AdjacencyBits:
    """Off-diagonal adjacency bits of the list `of` (a sibling Repeated): n(n-1) bits, row-major."""

    attr: str
    of: str


PRESENT_FLAG = Field("valid", 1, meaning="1: the group follows; 0: absent")

HEADER_LAYOUT = (
    Scalar("source", HEADER_SOURCE),
    Scalar("destination", HEADER_DESTINATION),
    Scalar("sequence", HEADER_SEQUENCE),
    Scalar("timestamp_s", TIMESTAMP),
)

LAYOUTS: dict[BeaconType, tuple] = {
    BeaconType.GLO_REQUEST: (
        Scalar("cluster_id", CLUSTER_ID),
        Scalar("mission_type", Field("mission_type", 4, max_code=int(max(MissionType)), meaning="MissionType")),
        Struct(
            "glo_con",
            GlobalConstraints,
            (
                Scalar("arena_size_m", Field("arena_size_m", 13, "m", step=1.0, meaning="arena side")),
                Scalar("depth_min_m", Field("depth_min_m", 11, "m", step=0.5, meaning="shallowest allowed depth")),
                Scalar("depth_max_m", Field("depth_max_m", 11, "m", step=0.5, meaning="deepest allowed depth")),
                Scalar("min_spacing_m", Field("min_spacing_m", 9, "m", step=0.1, meaning="minimum AUV spacing")),
            ),
        ),
        Repeated(
            "task_number",
            Field("count", 8, max_code=128, meaning="targets given to this cluster"),
            "n_targets",
            TaskTarget,
            (Scalar("target_id", TARGET_ID), Vector("coarse_position", COARSE_POSITION)),
        ),
    ),
    BeaconType.GLO_REPLY: (
        Scalar("cluster_id", CLUSTER_ID),
        Struct(
            "cluster_topo",
            ClusterTopology,
            (
                Repeated(
                    "members",
                    Field("count", 7, max_code=64, meaning="cluster members n"),
                    "n_members",
                    int,
                    (Scalar("", AUV_ID),),
                ),
                AdjacencyBits("adjacency", of="members"),
            ),
        ),
        Repeated(
            "exe_progress",
            Field("count", 8, max_code=128, meaning="tasks reported"),
            "n_progress",
            TaskProgress,
            (
                Scalar("target_id", TARGET_ID),
                Scalar("phase", Field("phase", 2, meaning="TaskPhase")),
                Scalar("progress", PROGRESS),
            ),
        ),
        Scalar("est_reward", EST_REWARD),
    ),
    BeaconType.LOC_REQUEST: (
        Scalar("cluster_id", CLUSTER_ID),
        Scalar("control_cycle_s", CONTROL_CYCLE),
        Struct("head_state", AUVState, (Vector("position", POSITION), Vector("velocity", VELOCITY3))),
        Repeated(
            "local_task",
            Field("count", 7, max_code=64, meaning="assignments (one per member)"),
            "n_tasks",
            LocalTask,
            (Scalar("auv_id", AUV_ID), Scalar("target_id", TARGET_ID), Scalar("ring_slot", RING_SLOT)),
        ),
        Repeated(
            "target_estimates",
            Field("count", 8, max_code=128, meaning="fused target estimates"),
            "n_estimates",
            TargetEstimate,
            (
                Scalar("target_id", TARGET_ID),
                Vector("position", EST_POSITION),
                Vector("velocity", EST_VELOCITY3),
                Scalar("position_std_m", POSITION_STD),
                Scalar("age_s", ESTIMATE_AGE),
                Scalar("ring_phase_rad", RING_PHASE),
            ),
        ),
    ),
    BeaconType.LOC_REPLY: (
        Struct("auv_state", AUVState, (Vector("position", POSITION), Vector("velocity", VELOCITY3))),
        Scalar("instant_reward", INSTANT_REWARD),
        Scalar("error_flag", Field("error_flag", ERROR_FLAG_BITS, meaning="ErrorFlag bits (samarl.execution.flags)")),
        Present(
            "detection",
            "has_detection",
            TargetDetection,
            (Scalar("target_id", TARGET_ID), Vector("relative_position", DETECTION_OFFSET3)),
        ),
    ),
}

MESSAGE_CLASSES: dict[BeaconType, type] = {
    BeaconType.GLO_REQUEST: GloRequest,
    BeaconType.GLO_REPLY: GloReply,
    BeaconType.LOC_REQUEST: LocRequest,
    BeaconType.LOC_REPLY: LocReply,
}
_TYPE_OF_CLASS = {cls: t for t, cls in MESSAGE_CLASSES.items()}

PAPER_NAMES = {
    BeaconType.GLO_REQUEST: "Glo_Request",
    BeaconType.GLO_REPLY: "Glo_Reply",
    BeaconType.LOC_REQUEST: "Loc_Request",
    BeaconType.LOC_REPLY: "Loc_Reply",
}


def _join(prefix: str, attr: str) -> str:
    return f"{prefix}.{attr}" if prefix and attr else (prefix or attr)


# ---------------------------------------------------------------------------------------------
# Bits
# ---------------------------------------------------------------------------------------------


class _BitWriter:
    def __init__(self) -> None:
        self.value = 0
        self.n = 0

    def put(self, code: int, bits: int) -> None:
        self.value = (self.value << bits) | code
        self.n += bits

    def to_bytes(self) -> bytes:
        pad = -self.n % 8
        return (self.value << pad).to_bytes((self.n + pad) // 8, "big")


class _BitReader:
    def __init__(self, data: bytes) -> None:
        self.value = int.from_bytes(data, "big")
        self.n = 8 * len(data)
        self.pos = 0

    def get(self, bits: int, path: str) -> int:
        if self.pos + bits > self.n:
            raise BeaconDecodeError(
                f"truncated: {path} needs bits {self.pos}..{self.pos + bits - 1} but the frame has {self.n} payload bits"
            )
        self.pos += bits
        return (self.value >> (self.n - self.pos)) & ((1 << bits) - 1)


def _encode_items(items: tuple, obj: Any, w: _BitWriter, path: str) -> None:
    for item in items:
        value = getattr(obj, item.attr) if item.attr else obj
        sub = _join(path, item.attr)
        if isinstance(item, Scalar):
            w.put(item.field.to_code(value, sub), item.field.bits)
        elif isinstance(item, Vector):
            if not isinstance(value, (tuple, list)) or len(value) != len(item.fields):
                raise ValueError(f"{sub}: expected {len(item.fields)} components, got {value!r}")
            for f, v in zip(item.fields, value):
                w.put(f.to_code(v, f"{sub}.{f.name}"), f.bits)
        elif isinstance(item, Struct):
            if not isinstance(value, item.cls):
                raise ValueError(f"{sub}: expected a {item.cls.__name__}, got {value!r}")
            _encode_items(item.items, value, w, sub)
        elif isinstance(item, Repeated):
            value = tuple(value)
            w.put(item.count.to_code(len(value), f"len({sub})"), item.count.bits)
            for k, entry in enumerate(value):
                _encode_items(item.items, entry, w, f"{sub}[{k}]")
        elif isinstance(item, Present):
            w.put(int(value is not None), PRESENT_FLAG.bits)
            if value is not None:
                _encode_items(item.items, value, w, sub)
        elif isinstance(item, AdjacencyBits):
            n = len(getattr(obj, item.of))
            for i, row in enumerate(value):
                for j in range(n):
                    if j != i:
                        w.put((row >> j) & 1, 1)


def _decode_items(items: tuple, r: _BitReader, path: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        sub = _join(path, item.attr)
        if isinstance(item, Scalar):
            out[item.attr] = item.field.from_code(r.get(item.field.bits, sub), sub)
        elif isinstance(item, Vector):
            out[item.attr] = tuple(
                f.from_code(r.get(f.bits, f"{sub}.{f.name}"), f"{sub}.{f.name}") for f in item.fields
            )
        elif isinstance(item, Struct):
            out[item.attr] = item.cls(**_decode_items(item.items, r, sub))
        elif isinstance(item, Repeated):
            n = item.count.from_code(r.get(item.count.bits, f"len({sub})"), f"len({sub})")
            entries = []
            for k in range(n):
                fields = _decode_items(item.items, r, f"{sub}[{k}]")
                entries.append(fields[""] if "" in fields else item.cls(**fields))
            out[item.attr] = tuple(entries)
        elif isinstance(item, Present):
            present = r.get(PRESENT_FLAG.bits, f"{sub}.valid")
            out[item.attr] = item.cls(**_decode_items(item.items, r, sub)) if present else None
        elif isinstance(item, AdjacencyBits):
            n = len(out[item.of])
            rows = []
            for i in range(n):
                row = 0
                for j in range(n):
                    if j != i:
                        row |= r.get(1, f"{sub}[{i}][{j}]") << j
                rows.append(row)
            out[item.attr] = tuple(rows)
    return out


def _payload_bits(items: tuple, counts: dict[str, int], sizes: dict[str, int]) -> int:
    total = 0
    for item in items:
        if isinstance(item, Scalar):
            total += item.field.bits
        elif isinstance(item, Vector):
            total += sum(f.bits for f in item.fields)
        elif isinstance(item, Struct):
            total += _payload_bits(item.items, counts, sizes)
        elif isinstance(item, Repeated):
            n = counts[item.count_name]
            sizes[item.attr] = n
            total += item.count.bits + n * _payload_bits(item.items, counts, sizes)
        elif isinstance(item, Present):
            total += PRESENT_FLAG.bits + (_payload_bits(item.items, counts, sizes) if counts[item.count_name] else 0)
        elif isinstance(item, AdjacencyBits):
            n = sizes[item.of]
            total += n * (n - 1)
    return total


def _count_names(items: tuple) -> list[str]:
    names: list[str] = []
    for item in items:
        if isinstance(item, (Repeated, Present)):
            names.append(item.count_name)
        if isinstance(item, (Struct, Repeated, Present)):
            names.extend(_count_names(item.items))
    return names


HEADER_BITS = HEADER_VERSION.bits + HEADER_TYPE.bits + sum(i.field.bits for i in HEADER_LAYOUT)


def bit_length(beacon_type: BeaconType, **counts: int) -> int:
    """Exact length in bits of a beacon on the air (header, payload, padding, CRC) = 8 * len(encode(msg)).

    Counts by type: GLO_REQUEST ``n_targets``; GLO_REPLY ``n_members``, ``n_progress``;
    LOC_REQUEST ``n_tasks``, ``n_estimates``; LOC_REPLY ``has_detection`` (0 or 1).
    """
    beacon_type = BeaconType(beacon_type)
    layout = LAYOUTS[beacon_type]
    allowed = _count_names(layout)
    if set(counts) != set(allowed):
        raise ValueError(f"bit_length({beacon_type.name}) takes counts {allowed}, got {sorted(counts)}")
    for name, n in counts.items():
        if isinstance(n, bool):
            n = int(n)
        if not isinstance(n, int) or n < 0:
            raise ValueError(f"bit_length: {name}={n!r} must be a non-negative integer")
        counts[name] = n
    body = HEADER_BITS + _payload_bits(layout, counts, {})
    return 8 * math.ceil(body / 8) + CRC_BITS


def message_bit_length(msg: Beacon) -> int:
    """`bit_length` of one message, from its list sizes."""
    t = _beacon_type_of(msg)
    counts: dict[str, int] = {}

    def walk(items: tuple, obj: Any) -> None:
        for item in items:
            if isinstance(item, Struct):
                walk(item.items, getattr(obj, item.attr))
            elif isinstance(item, Repeated):
                counts[item.count_name] = len(getattr(obj, item.attr))
            elif isinstance(item, Present):
                counts[item.count_name] = int(getattr(obj, item.attr) is not None)

    walk(LAYOUTS[t], msg)
    return bit_length(t, **counts)


def _beacon_type_of(msg: Any) -> BeaconType:
    try:
        return _TYPE_OF_CLASS[type(msg)]
    except KeyError:
        raise ValueError(
            f"encode: {type(msg).__name__} is not a beacon; expected one of "
            f"{', '.join(c.__name__ for c in MESSAGE_CLASSES.values())}"
        ) from None


# ---------------------------------------------------------------------------------------------
# Encode / decode
# ---------------------------------------------------------------------------------------------


def encode(msg: Beacon) -> bytes:
    """Pack a beacon into its frame; ValueError naming the field if a value cannot be represented."""
    t = _beacon_type_of(msg)
    name = type(msg).__name__
    msg.validate()
    w = _BitWriter()
    w.put(PROTOCOL_VERSION, HEADER_VERSION.bits)
    w.put(int(t), HEADER_TYPE.bits)
    if not isinstance(msg.header, Header):
        raise ValueError(f"{name}.header: expected a Header, got {msg.header!r}")
    _encode_items(HEADER_LAYOUT, msg.header, w, f"{name}.header")
    _encode_items(LAYOUTS[t], msg, w, name)
    body = w.to_bytes()
    return body + crc16_ccitt_false(body).to_bytes(2, "big")


MIN_FRAME_BYTES = min(bit_length(t, **{c: 0 for c in _count_names(LAYOUTS[t])}) for t in BeaconType) // 8


def decode(data: bytes) -> Beacon:
    """Unpack one frame. Anything malformed raises `BeaconDecodeError` with the reason, and nothing else."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise BeaconDecodeError(f"expected bytes, got {type(data).__name__}")
    data = bytes(data)
    if len(data) < MIN_FRAME_BYTES:
        raise BeaconDecodeError(f"truncated: {len(data)} bytes, the shortest beacon has {MIN_FRAME_BYTES}")
    body, received = data[:-2], int.from_bytes(data[-2:], "big")
    computed = crc16_ccitt_false(body)
    if computed != received:
        raise BeaconDecodeError(f"CRC mismatch: frame carries 0x{received:04X}, contents give 0x{computed:04X}")
    r = _BitReader(body)
    version = r.get(HEADER_VERSION.bits, "header.version")
    if version != PROTOCOL_VERSION:
        raise BeaconDecodeError(f"unsupported protocol version {version} (this codec speaks {PROTOCOL_VERSION})")
    code = r.get(HEADER_TYPE.bits, "header.type")
    try:
        t = BeaconType(code)
    except ValueError:
        raise BeaconDecodeError(f"unknown beacon type code {code}; known: {[int(b) for b in BeaconType]}") from None
    cls = MESSAGE_CLASSES[t]
    header = Header(**_decode_items(HEADER_LAYOUT, r, f"{cls.__name__}.header"))
    msg = cls(header=header, **_decode_items(LAYOUTS[t], r, cls.__name__))
    spare = r.n - r.pos
    if spare >= 8:
        raise BeaconDecodeError(f"{spare // 8} trailing bytes after a complete {cls.__name__}")
    if r.get(spare, "padding") != 0:
        raise BeaconDecodeError("non-zero padding bits before the CRC")
    try:
        msg.validate()
    except ValueError as exc:
        raise BeaconDecodeError(f"inconsistent {cls.__name__}: {exc}") from None
    return msg


# ---------------------------------------------------------------------------------------------
# Documentation tables (docs/communication.md is generated from these)
# ---------------------------------------------------------------------------------------------


def _rows(items: tuple, prefix: str, per: str) -> Iterator[tuple[str, str, Field | None, str]]:
    """(field path, bits, spec, repeat note) for every node of a layout, in bit order."""
    for item in items:
        sub = _join(prefix, item.attr)
        if isinstance(item, Scalar):
            yield sub or item.field.name, str(item.field.bits), item.field, per
        elif isinstance(item, Vector):
            for f in item.fields:
                yield f"{sub}.{f.name}", str(f.bits), f, per
        elif isinstance(item, Struct):
            yield from _rows(item.items, sub, per)
        elif isinstance(item, Repeated):
            yield f"len({sub})", str(item.count.bits), item.count, per
            yield from _rows(item.items, f"{sub}[k]", f"x {item.count_name}")
        elif isinstance(item, Present):
            yield f"{sub}.valid", str(PRESENT_FLAG.bits), PRESENT_FLAG, per
            yield from _rows(item.items, sub, f"if {item.count_name}")
        elif isinstance(item, AdjacencyBits):
            yield sub, "n(n-1)", None, "n = len(" + _join(prefix, item.of) + ")"


def _range_text(f: Field | None) -> tuple[str, str, str]:
    if f is None:
        return "bit j of row i: i heard j", "-", "-"
    if f.step is None:
        return f"0..{f.top_code}", "1", "reject"
    return f"{f.lo:g} .. {f.hi:g}", f"{f.step:g}", "wrap" if f.wrap else "saturate" if f.saturate else "reject"


def layout_markdown(beacon_type: BeaconType | None = None) -> str:
    """Markdown table of one beacon's payload (or of the header when `beacon_type` is None)."""
    head = "| field | bits | range | resolution | unit | out of range | repeat | meaning |\n|---|---|---|---|---|---|---|---|\n"
    if beacon_type is None:
        rows = [
            ("version", str(HEADER_VERSION.bits), HEADER_VERSION, ""),
            ("type", str(HEADER_TYPE.bits), HEADER_TYPE, ""),
            *_rows(HEADER_LAYOUT, "", ""),
        ]
    else:
        rows = list(_rows(LAYOUTS[BeaconType(beacon_type)], "", ""))
    lines = []
    for path, bits, f, per in rows:
        rng, res, oor = _range_text(f)
        unit = f.unit if f is not None else ""
        meaning = f.meaning if f is not None else "off-diagonal adjacency bits, row-major"
        lines.append(f"| `{path}` | {bits} | {rng} | {res} | {unit} | {oor} | {per} | {meaning} |")
    return head + "\n".join(lines) + "\n"
