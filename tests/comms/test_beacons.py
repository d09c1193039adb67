"""The beacon codec: bit-exact round trips, exact bit counts, and decode that only ever fails cleanly."""

from __future__ import annotations

import dataclasses
import math
import pathlib
import re

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from beacon_strategies import assert_close_to_quantised, beacons, loc_replies
from samarl.comms import beacons as bc
from samarl.comms.beacons import codec as beacon_codec
from samarl.comms.crc import crc16_ccitt_false
from samarl.execution.flags import ErrorFlag

FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
DOC = pathlib.Path(__file__).resolve().parents[2] / "docs" / "communication.md"


def _header() -> bc.Header:
    return bc.Header(source=bc.auv_address(2), destination=bc.USV_ADDRESS, sequence=7, timestamp_s=12.5)


def _loc_reply(**kw) -> bc.LocReply:
    fields = dict(
        header=_header(),
        auv_state=bc.AUVState((10.0, -20.0, -35.0), (1.2, 0.0, -0.1)),
        instant_reward=0.5,
        error_flag=int(ErrorFlag.COLLISION_RISK | ErrorFlag.THRUST_SATURATED),
        detection=bc.TargetDetection(1, (30.0, -4.0, 2.0)),
    )
    fields.update(kw)
    return bc.LocReply(**fields)


def _head_state() -> bc.AUVState:
    return bc.AUVState((0.0, 0.0, -30.0), (0.5, 0.0, 0.0))


def _with_crc(body: bytes) -> bytes:
    return body + crc16_ccitt_false(body).to_bytes(2, "big")


@FUZZ
@given(beacons)
def test_round_trip_is_exact_within_quantisation(msg):
    assert_close_to_quantised(msg, bc.decode(bc.encode(msg)))


@FUZZ
@given(beacons)
def test_decoded_beacon_reencodes_to_the_same_bytes(msg):
    data = bc.encode(msg)
    assert bc.encode(bc.decode(data)) == data


@FUZZ
@given(beacons)
def test_bit_length_is_the_length_on_the_air(msg):
    assert bc.message_bit_length(msg) == 8 * len(bc.encode(msg))


def test_bit_length_counts_each_list_entry():
    one = bc.bit_length(bc.BeaconType.LOC_REQUEST, n_tasks=1, n_estimates=1)
    two_tasks = bc.bit_length(bc.BeaconType.LOC_REQUEST, n_tasks=9, n_estimates=1)
    assert two_tasks - one == 8 * 21  # 8 more tasks of 8 + 7 + 6 bits, byte-aligned exactly here


def test_bit_length_rejects_counts_of_another_beacon():
    with pytest.raises(ValueError, match="n_targets"):
        bc.bit_length(bc.BeaconType.LOC_REPLY, n_targets=2)


@FUZZ
@given(st.binary(max_size=80))
def test_random_bytes_raise_only_beacon_decode_error(data):
    with pytest.raises(bc.BeaconDecodeError):
        bc.decode(data)


@FUZZ
@given(st.binary(min_size=12, max_size=80))
def test_random_frames_with_valid_crc_fail_cleanly_or_are_canonical(body):
    data = _with_crc(body)
    try:
        msg = bc.decode(data)
    except bc.BeaconDecodeError:
        return
    assert bc.encode(msg) == data


@FUZZ
@given(beacons, st.data())
def test_truncated_frames_are_rejected(msg, data):
    frame = bc.encode(msg)
    cut = data.draw(st.integers(0, len(frame) - 1))
    with pytest.raises(bc.BeaconDecodeError):
        bc.decode(frame[:cut])


@FUZZ
@given(beacons, st.data())
def test_one_and_two_bit_flips_are_caught_by_the_crc(msg, data):
    frame = bytearray(bc.encode(msg))
    n_bits = 8 * len(frame)
    flips = data.draw(st.lists(st.integers(0, n_bits - 1), min_size=1, max_size=2, unique=True))
    for bit in flips:
        frame[bit // 8] ^= 0x80 >> (bit % 8)
    with pytest.raises(bc.BeaconDecodeError, match="CRC"):
        bc.decode(bytes(frame))


def test_trailing_bytes_are_rejected():
    frame = bc.encode(_loc_reply())
    with pytest.raises(bc.BeaconDecodeError, match="trailing"):
        bc.decode(_with_crc(frame[:-2] + b"\x00"))


def test_unknown_type_is_rejected():
    body = bytearray(bc.encode(_loc_reply())[:-2])
    body[0] = (bc.PROTOCOL_VERSION << 4) | 9
    with pytest.raises(bc.BeaconDecodeError, match="unknown beacon type code 9"):
        bc.decode(_with_crc(bytes(body)))


def test_unknown_version_is_rejected():
    body = bytearray(bc.encode(_loc_reply())[:-2])
    body[0] = (2 << 4) | int(bc.BeaconType.LOC_REPLY)
    with pytest.raises(bc.BeaconDecodeError, match="version 2"):
        bc.decode(_with_crc(bytes(body)))


def test_count_out_of_range_is_rejected():
    reply = bc.GloReply(_header(), 0, bc.ClusterTopology((), ()), (), 0.0)
    frame = bytearray(bc.encode(reply)[:-2])
    # The member count (7 bits) follows the 66 header bits and the 6-bit cluster id: bits 72..78.
    value = int.from_bytes(frame, "big") | (65 << (8 * len(frame) - 79))
    with pytest.raises(bc.BeaconDecodeError, match="out of range"):
        bc.decode(_with_crc(value.to_bytes(len(frame), "big")))


def test_non_bytes_input_is_a_decode_error():
    with pytest.raises(bc.BeaconDecodeError, match="expected bytes"):
        bc.decode("not a frame")  # type: ignore[arg-type]


def test_out_of_range_true_state_names_the_field():
    msg = _loc_reply(auv_state=bc.AUVState((10.0, 5000.0, -35.0), (0.0, 0.0, 0.0)))
    with pytest.raises(ValueError, match=r"LocReply\.auv_state\.position\.y=5000"):
        bc.encode(msg)


def test_non_finite_value_names_the_field():
    msg = _loc_reply(auv_state=bc.AUVState((10.0, 0.0, -35.0), (float("nan"), 0.0, 0.0)))
    with pytest.raises(ValueError, match=r"auv_state\.velocity\.x=nan is not finite"):
        bc.encode(msg)


def test_estimated_field_saturates_at_its_range_end():
    msg = _loc_reply(instant_reward=-100.0, detection=bc.TargetDetection(0, (1000.0, 0.0, 0.0)))
    out = bc.decode(bc.encode(msg))
    assert out.instant_reward == bc.INSTANT_REWARD.lo
    assert out.detection.relative_position[0] == pytest.approx(bc.DETECTION_OFFSET.hi)


def test_inconsistent_ring_slots_are_rejected_on_encode():
    est = bc.TargetEstimate(0, (0.0, 0.0, -10.0), (0.0, 0.0, 0.0), 1.0, 0.0, 0.0)
    tasks = (bc.LocalTask(0, 0, 0), bc.LocalTask(1, 0, 0))
    with pytest.raises(ValueError, match="ring slots of target 0"):
        bc.encode(bc.LocRequest(_header(), 0, 1.0, _head_state(), tasks, (est,)))


def test_ring_phase_wraps_to_the_same_angle():
    for phase, want in [(math.pi, -math.pi), (-math.pi, -math.pi), (2 * math.pi + 0.5, 0.5), (-7.0, 2 * math.pi - 7.0)]:
        est = bc.TargetEstimate(0, (0.0, 0.0, -10.0), (0.0, 0.0, 0.0), 1.0, 0.0, phase)
        msg = bc.LocRequest(_header(), 0, 1.0, _head_state(), (bc.LocalTask(0, 0, 0),), (est,))
        got = bc.decode(bc.encode(msg)).target_estimates[0].ring_phase_rad
        assert got == pytest.approx(want, abs=bc.RING_PHASE.step / 2), (phase, got)


def test_head_state_out_of_range_names_the_field():
    est = bc.TargetEstimate(0, (0.0, 0.0, -10.0), (0.0, 0.0, 0.0), 1.0, 0.0, 0.0)
    head = bc.AUVState((4000.0, 0.0, -30.0), (0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match=r"LocRequest\.head_state\.position\.x=4000"):
        bc.encode(bc.LocRequest(_header(), 0, 1.0, head, (bc.LocalTask(0, 0, 0),), (est,)))


def test_a_group_of_the_wrong_type_names_the_field():
    with pytest.raises(ValueError, match=r"LocReply\.auv_state: expected a AUVState"):
        bc.encode(_loc_reply(auv_state=((0.0, 0.0, -1.0), (0.0, 0.0, 0.0))))


def test_a_wrapping_field_must_use_every_code_and_not_saturate():
    with pytest.raises(ValueError, match="wrapping field"):
        bc.Field("angle", 8, "rad", lo=-4.0, step=1 / 32, max_code=200, wrap=True)
    with pytest.raises(ValueError, match="wrapping field"):
        bc.Field("angle", 8, "rad", lo=-4.0, step=1 / 32, saturate=True, wrap=True)


def test_adjacency_diagonal_is_rejected_on_encode():
    topo = bc.ClusterTopology((3, 4), (0b01, 0b01))
    with pytest.raises(ValueError, match=r"adjacency\[0\] has its diagonal bit set"):
        bc.encode(bc.GloReply(_header(), 0, topo, (), 0.0))


@settings(max_examples=30, deadline=None)
@given(loc_replies())
def test_absent_detection_is_the_valid_bit_and_saves_its_bits(msg):
    out = bc.decode(bc.encode(msg))
    assert (out.detection is None) == (msg.detection is None)
    without = dataclasses.replace(msg, detection=None)
    with_det = dataclasses.replace(msg, detection=bc.TargetDetection(0, (1.0, 2.0, 3.0)))
    assert len(bc.encode(without)) < len(bc.encode(with_det))


def test_docs_tables_match_the_codec():
    text = DOC.read_text()
    for t in [None, *bc.BeaconType]:
        assert bc.layout_markdown(t) in text, (
            f"docs/communication.md is stale for {t}: rerun docs/figures/make_link_budget.py"
        )


def test_docs_name_every_field_of_spec_section_5():
    text = DOC.read_text()
    for name in [
        "Mission_type",
        "Glo_con",
        "Task_number",
        "Cluster_topo",
        "Exe_progress",
        "Est_reward",
        "Local_task",
        "Control_cycle",
        "AUV_state",
        "Instant_reward",
        "Error_flag",
    ]:
        assert re.search(rf"`{name}`", text), name


# docs/communication.md's beacon fields and where the codec carries them (docs/communication.md, "Beacons").
SPEC_FIELDS = {
    "Mission_type": (bc.BeaconType.GLO_REQUEST, "mission_type"),
    "Glo_con": (bc.BeaconType.GLO_REQUEST, "glo_con."),
    "Task_number": (bc.BeaconType.GLO_REQUEST, "task_number[k]."),
    "Cluster_topo": (bc.BeaconType.GLO_REPLY, "cluster_topo."),
    "Exe_progress": (bc.BeaconType.GLO_REPLY, "exe_progress[k]."),
    "Est_reward": (bc.BeaconType.GLO_REPLY, "est_reward"),
    "Local_task": (bc.BeaconType.LOC_REQUEST, "local_task[k]."),
    "fused target estimate": (bc.BeaconType.LOC_REQUEST, "target_estimates[k]."),
    "Control_cycle": (bc.BeaconType.LOC_REQUEST, "control_cycle_s"),
    "AUV_state": (bc.BeaconType.LOC_REPLY, "auv_state."),
    "Instant_reward": (bc.BeaconType.LOC_REPLY, "instant_reward"),
    "Error_flag": (bc.BeaconType.LOC_REPLY, "error_flag"),
    "own target detection": (bc.BeaconType.LOC_REPLY, "detection."),
}


@pytest.mark.parametrize("name", sorted(SPEC_FIELDS))
def test_every_field_of_spec_section_5_has_bits_in_its_beacon(name):
    beacon, prefix = SPEC_FIELDS[name]
    paths = [path for path, *_ in beacon_codec._rows(bc.LAYOUTS[beacon], "", "")]
    assert any(p == prefix or (prefix.endswith(".") and p.startswith(prefix)) for p in paths), (name, paths)
