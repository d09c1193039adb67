"""What the acoustic network's buffers hold per packet: the beacon type codes, the link classes
of the accounting, the column layout of a Loc_Reply row and of a Loc_Request's per-member row, and
`take`, the gather every step of the fast path uses."""

from __future__ import annotations

import torch

from samarl.comms.beacons import BeaconType

GLO_REQUEST, GLO_REPLY = int(BeaconType.GLO_REQUEST), int(BeaconType.GLO_REPLY)
LOC_REQUEST, LOC_REPLY = int(BeaconType.LOC_REQUEST), int(BeaconType.LOC_REPLY)

# Link classes of the accounting: the four beacons to their addressee, and Loc_Replies overheard.
LINK_CLASSES = ("Glo_Request", "Loc_Request", "Loc_Reply", "Loc_Reply overheard", "Glo_Reply")
# Per class: packets sent, receptions expected (receiver alive), delivered, summed latency [s] of
# those delivered, and of the expected ones those shadowed by an obstacle and those overlapped
# (another packet of the band, or the receiver's own transmission, during the reception).
TALLY_COLUMNS = ("packets", "expected", "delivered", "latency_sum_s", "shadowed", "overlapped")
_CLASS_OF_TYPE = {GLO_REQUEST: 0, LOC_REQUEST: 1, LOC_REPLY: 2, GLO_REPLY: 4}
OVERHEARD = 3

# Loc_Reply content, one row per packet: AUV_state, Instant_reward, Error_flag, detection.
_R_POS, _R_VEL, _R_REWARD, _R_FLAGS, _R_VALID, _R_TARGET, _R_INFO, _R_Z = (
    slice(0, 3),
    slice(3, 6),
    6,
    7,
    8,
    9,
    slice(10, 19),
    slice(19, 22),
)
REPLY_WIDTH = 22
# Loc_Request content per member: Local_task (target, ring slot, group), the target's estimate
# and its ring phase. The head's own AUV_state rides in the packet's Loc_Reply-shaped row.
_T_TARGET, _T_SLOT, _T_GROUP, _T_EST, _T_PHASE = 0, 1, 2, slice(3, 11), 11
TASK_WIDTH = 12


def take(x: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """x[index] along dim 0 by `index_select`, about 4x faster than advanced indexing on the CPU."""
    return x.index_select(0, index)
