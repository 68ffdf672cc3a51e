"""The graph's fixed-layout messages as CDR bytes, read and written with numpy.

rclpy turns every received message into Python message objects (a PoseArray of 10 poses is
31 objects, ~0.1 ms here) and builds them field by field to publish; for the stamped
geometry messages of the lock-step (PoseStamped, TwistStamped, Odometry, PoseArray) that was
the largest share of a TTI's CPU time. Their serialized form (XCDR1, little endian) is a
header -- stamp (int32 sec, uint32 nanosec), frame_id (uint32 length with the NUL, the
bytes) --, for Odometry one more string (child_frame_id), for PoseArray a uint32 count, then
a block of float64 at an 8-byte boundary. So a node subscribes with ``raw=True`` and reads
the stamp and the float64 block straight from the bytes, and publishes bytes written into a
template that rclpy itself serialized. The messages on the wire are the standard ones
(``ros2 topic echo`` shows them as usual); the decoder checks the sizes and refuses
anything else with a ValueError. Alignment is relative to the byte after the 4-byte
encapsulation header.
"""

from __future__ import annotations

import math
import struct

import numpy as np
from rclpy.serialization import serialize_message

from . import protocol

_ENCAPSULATION = b'\x00\x01'  # CDR, little endian
_BASE = 4
_STAMP = struct.Struct('<iI')
_UINT = struct.Struct('<I')


def _align(offset: int, n: int) -> int:
    return (offset + n - 1) & -n


def _float_block(raw: bytes, strings: int, counted: bool, what: str) -> tuple[int, int, int]:
    """(stamp ns, absolute offset of the float64 block, the count or -1)."""
    if len(raw) < _BASE + 12 or raw[:2] != _ENCAPSULATION:
        raise ValueError(f'{what}: not a little-endian CDR message of its type')
    sec, nanosec = _STAMP.unpack_from(raw, _BASE)
    pos = 8
    for _ in range(1 + strings):
        pos = _align(pos, 4)
        (length,) = _UINT.unpack_from(raw, _BASE + pos)
        pos += 4 + length
        if _BASE + pos > len(raw):
            raise ValueError(f'{what}: truncated message (a string of {length} bytes)')
    count = -1
    if counted:
        pos = _align(pos, 4)
        if _BASE + pos + 4 > len(raw):
            raise ValueError(f'{what}: truncated message (no count)')
        (count,) = _UINT.unpack_from(raw, _BASE + pos)
        pos += 4
    return protocol.stamp_to_ns(sec, nanosec), _BASE + _align(pos, 8), count


class Layout:
    """A stamped message type with ``doubles`` float64 at its end (per element of a counted
    sequence if ``counted``), after ``strings`` strings that follow the header."""

    def __init__(self, doubles: int, strings: int = 0, counted: bool = False):
        self.doubles, self.strings, self.counted = doubles, strings, counted

    def decode(self, raw: bytes, what: str, count: int = 1) -> tuple[int, np.ndarray]:
        """(stamp ns, float64 array (count, doubles) -- a read-only view of ``raw``)."""
        ns, offset, got = _float_block(raw, self.strings, self.counted, what)
        if self.counted and got != count:
            raise ValueError(f'{what}: expected {count} poses, got {got}')
        end = offset + 8 * self.doubles * count
        if not end <= len(raw) <= end + 3:  # the payload may be padded to 4 bytes
            raise ValueError(f'{what}: {len(raw)} bytes, expected {end} for its type')
        return ns, np.frombuffer(raw, '<f8', self.doubles * count, offset).reshape(
            count, self.doubles)

    def decode_values(self, raw: bytes, what: str, count: int = 1) -> tuple[int, tuple]:
        """``decode`` as Python floats: (stamp ns, the count x doubles float64 of the block,
        flat, in order), the same checks; numpy's per-call overhead is most of a small
        message's decoding."""
        ns, offset, got = _float_block(raw, self.strings, self.counted, what)
        if self.counted and got != count:
            raise ValueError(f'{what}: expected {count} poses, got {got}')
        n = self.doubles * count
        end = offset + 8 * n
        if not end <= len(raw) <= end + 3:  # the payload may be padded to 4 bytes
            raise ValueError(f'{what}: {len(raw)} bytes, expected {end} for its type')
        return ns, _doubles(n).unpack_from(raw, offset)

    def writer(self, template) -> 'Writer':
        return Writer(self, template)


class Writer:
    """Writes the stamp and the float64 block into a copy of ``template`` (a message of the
    layout's type, serialized once by rclpy) and returns the bytes to publish."""

    def __init__(self, layout: Layout, template):
        self.buffer = bytearray(serialize_message(template))
        count = len(template.poses) if layout.counted else 1
        _, offset, _ = _float_block(bytes(self.buffer), layout.strings, layout.counted,
                                    type(template).__name__)
        self.block = np.frombuffer(self.buffer, '<f8', layout.doubles * count, offset).reshape(
            count, layout.doubles)
        self._offset = offset
        self._doubles = layout.doubles

    def put(self, index: int, values, element: int = 0) -> None:
        """Write the floats ``values`` at ``block[element, index:]`` (struct, not numpy)."""
        _doubles(len(values)).pack_into(self.buffer, self._offset + 8 * (
            element * self._doubles + index), *values)

    def put_rows(self, rows) -> None:
        """``put(0, row, element)`` for every element (e.g. the positions of a PoseArray)."""
        pack = _doubles(len(rows[0])).pack_into
        stride = 8 * self._doubles
        offset = self._offset
        for row in rows:
            pack(self.buffer, offset, *row)
            offset += stride

    def bytes(self, ns: int) -> bytes:
        sec, nanosec = protocol.ns_to_stamp(ns)
        _STAMP.pack_into(self.buffer, _BASE, sec, nanosec)
        return bytes(self.buffer)


_DOUBLES: dict[int, struct.Struct] = {}


def _doubles(n: int) -> struct.Struct:
    """struct of n little-endian float64 (cached)."""
    packer = _DOUBLES.get(n)
    if packer is None:
        packer = _DOUBLES[n] = struct.Struct(f'<{n}d')
    return packer


#: geometry_msgs/PoseStamped: position (0..2), orientation (3..6)
POSE_STAMPED = Layout(7)
#: geometry_msgs/TwistStamped: linear (0..2), angular (3..5)
TWIST_STAMPED = Layout(6)
#: nav_msgs/Odometry: pose position (0..2), orientation (3..6), covariance (7..42), twist
#: linear (43..45), angular (46..48), covariance (49..84)
ODOMETRY = Layout(85, strings=1)
ODOMETRY_LINEAR = slice(43, 46)
#: geometry_msgs/PoseArray: per pose, position (0..2), orientation (3..6)
POSE_ARRAY = Layout(7, counted=True)


def finite(values: np.ndarray, what: str) -> np.ndarray:
    """A float64 copy of ``values``; ValueError if one is not finite."""
    out = np.array(values, dtype=np.float64)
    if not np.isfinite(out).all():
        raise ValueError(f'{what}: non-finite value in {out.tolist()}')
    return out


def positions(block: np.ndarray, what: str) -> list[list[float]]:
    """The positions (the first 3 doubles of every element) of a decoded counted layout's
    block (a PoseArray) as lists of Python floats; ValueError if one is not finite."""
    rows = block[:, :3].tolist()
    isfinite = math.isfinite
    for x, y, z in rows:
        if not (isfinite(x) and isfinite(y) and isfinite(z)):
            raise ValueError(f'{what}: non-finite value in {rows}')
    return rows


def diagnostic_statuses(raw: bytes, what: str) -> tuple[int, list]:
    """A diagnostic_msgs/DiagnosticArray from its bytes: (stamp ns, [(level, name, message,
    hardware_id, {key: value})]) -- for the lock-step's DiagnosticArrays (channel/ack,
    metrics/tti), which are read on every TTI. ValueError if the bytes are not one."""
    size = len(raw)
    unpack = _UINT.unpack_from
    # positions are absolute; CDR aligns relative to _BASE, itself a multiple of 4

    def uint(pos: int) -> tuple[int, int]:
        pos = (pos + 3) & -4
        if pos + 4 > size:
            raise ValueError(f'{what}: truncated DiagnosticArray')
        return unpack(raw, pos)[0], pos + 4

    def strings(pos: int, n: int) -> tuple[list[str], int]:
        """n consecutive strings from ``pos``."""
        out = []
        for _ in range(n):
            pos = (pos + 3) & -4
            if pos + 4 > size:
                raise ValueError(f'{what}: truncated DiagnosticArray')
            start = pos + 4
            pos = start + unpack(raw, pos)[0]
            if pos <= start or pos > size or raw[pos - 1] != 0:
                raise ValueError(f'{what}: malformed string in a DiagnosticArray')
            out.append(raw[start:pos - 1])
        try:
            return [b.decode('utf-8') for b in out], pos
        except UnicodeDecodeError:
            raise ValueError(f'{what}: a string that is not UTF-8') from None

    if size < _BASE + 12 or raw[:2] != _ENCAPSULATION:
        raise ValueError(f'{what}: not a little-endian CDR message of its type')
    sec, nanosec = _STAMP.unpack_from(raw, _BASE)
    _, pos = strings(_BASE + 8, 1)  # frame_id
    count, pos = uint(pos)
    statuses = []
    for _ in range(count):
        if pos >= size:
            raise ValueError(f'{what}: truncated DiagnosticArray')
        level = raw[pos]
        (name, message, hardware_id), pos = strings(pos + 1, 3)
        n_values, pos = uint(pos)
        if n_values > size:  # (each value takes at least 16 bytes)
            raise ValueError(f'{what}: truncated DiagnosticArray')
        texts, pos = strings(pos, 2 * n_values)
        statuses.append((level, name, message, hardware_id,
                         dict(zip(texts[::2], texts[1::2]))))
    return protocol.stamp_to_ns(sec, nanosec), statuses


def diagnostic_values(statuses: list, name: str, what: str) -> dict[str, str]:
    """The values of the first status called ``name`` (as messages.diagnostic_values)."""
    for status in statuses:
        if status[1] == name:
            return status[4]
    raise ValueError(f'{what}: no status named {name!r} in the DiagnosticArray')


def diagnostic_array_bytes(ns: int, name: str, message: str, values: dict,
                           level: bytes = b'\x00', hardware_id: str = '') -> bytes:
    """The bytes of messages.diagnostic_array(ns, name, message, values, level, hardware_id)
    (one status, frame_id ''), written without building the message objects."""
    sec, nanosec = protocol.ns_to_stamp(ns)
    parts = [_DIAGNOSTIC_HEAD, _STAMP.pack(sec, nanosec), _ONE_STATUS, level]
    pos = _AFTER_LEVEL
    texts = [name, message, hardware_id]
    for key, value in values.items():
        texts.append(key)
        texts.append(str(value))
    count_at = 3  # the number of values comes after the status's three strings
    for i, text in enumerate(texts):
        if i == count_at:
            pad = -pos & 3
            parts.append(_PADDING[pad] + _UINT.pack(len(values)))
            pos += pad + 4
        chunk = _STRING_CHUNKS.get((text, pos & 3))
        if chunk is None:
            chunk = _string_chunk(text, pos)
        parts.append(chunk)
        pos += len(chunk)
    if len(texts) == count_at:  # no values
        parts.append(_PADDING[-pos & 3] + _UINT.pack(0))
    return b''.join(parts)


def _string_chunk(text: str, pos: int) -> bytes:
    """A CDR string written at absolute offset ``pos``: padding to 4, length with the NUL,
    the UTF-8 bytes, NUL. Remembered (up to a bound) for the texts that repeat (keys,
    names, small numbers); the others are made again each time."""
    data = text.encode('utf-8')
    chunk = _PADDING[-pos & 3] + _UINT.pack(len(data) + 1) + data + b'\x00'
    if len(_STRING_CHUNKS) < _STRING_CHUNKS_MAX:
        _STRING_CHUNKS[(text, pos & 3)] = chunk
    return chunk


_DIAGNOSTIC_HEAD = _ENCAPSULATION + b'\x00\x00'
_ONE_STATUS = _UINT.pack(1) + b'\x00' + b'\x00' * 3 + _UINT.pack(1)  # frame_id '', 1 status
_AFTER_LEVEL = len(_DIAGNOSTIC_HEAD) + _STAMP.size + len(_ONE_STATUS) + 1
_PADDING = (b'', b'\x00', b'\x00\x00', b'\x00\x00\x00')
_STRING_CHUNKS: dict[tuple[str, int], bytes] = {}
_STRING_CHUNKS_MAX = 4096
