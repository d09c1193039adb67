"""The beacons on the air: bits, `encode`, `decode`, bit counts and the layout tables."""

from __future__ import annotations

import math
from typing import Any, Iterator

from samarl.comms.beacons.fields import (
    BeaconDecodeError,
    BeaconType,
    CRC_BITS,
    Field,
    HEADER_TYPE,
    HEADER_VERSION,
    PROTOCOL_VERSION,
)
from samarl.comms.beacons.messages import (
    AdjacencyBits,
    Beacon,
    HEADER_LAYOUT,
    Header,
    LAYOUTS,
    MESSAGE_CLASSES,
    PRESENT_FLAG,
    Present,
    Repeated,
    Scalar,
    Struct,
    Vector,
    _TYPE_OF_CLASS,
    _join,
)
from samarl.comms.crc import crc16_ccitt_false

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
