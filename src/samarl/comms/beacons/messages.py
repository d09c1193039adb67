"""The four beacons as dataclasses, and their layouts: the order of the bits, one node per field
or group (`LAYOUTS`, read by the codec, the batched fast path and the docs' tables)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Union

from samarl.comms.beacons.fields import (
    AUV_ID,
    BeaconType,
    CLUSTER_ID,
    COARSE_POSITION,
    CONTROL_CYCLE,
    DETECTION_OFFSET3,
    ESTIMATE_AGE,
    EST_POSITION,
    EST_REWARD,
    EST_VELOCITY3,
    Field,
    HEADER_DESTINATION,
    HEADER_SEQUENCE,
    HEADER_SOURCE,
    INSTANT_REWARD,
    MissionType,
    POSITION,
    POSITION_STD,
    PROGRESS,
    RING_PHASE,
    RING_SLOT,
    TARGET_ID,
    TIMESTAMP,
    VELOCITY3,
)
from samarl.execution.flags import ERROR_FLAG_BITS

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
