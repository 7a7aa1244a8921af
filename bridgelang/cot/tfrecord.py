"""TFRecord files of ``tf.train.Example`` records, read without TensorFlow.

TFDS writes every data set (RLDS ones included) as TFRecord files: each record is a little-endian
uint64 length, its masked CRC-32C, the payload and the payload's masked CRC-32C. The payload is a
``tf.train.Example`` protocol buffer: a map from feature name to a ``BytesList``, ``FloatList``
or ``Int64List``. Only the features asked for are decoded: an episode's record holds every
camera's JPEGs, and a reader wants one camera and the instruction.

The length's CRC is checked (8 bytes: a misframed file is caught at once). The payload's is not:
a pure-Python CRC over megabytes of JPEG per episode would cost more than the rest of the read,
and a corrupt payload fails to decode as an Example, or its image fails to decode, with the
file and record named either way.
"""

from __future__ import annotations

import struct
from pathlib import Path
from typing import Iterator


class TFRecordError(ValueError):
    pass


def _crc32c_table() -> list[int]:
    table = []
    for n in range(256):
        c = n
        for _ in range(8):
            c = (c >> 1) ^ 0x82F63B78 if c & 1 else c >> 1
        table.append(c)
    return table


_TABLE = _crc32c_table()


def crc32c(data: bytes) -> int:
    c = 0xFFFFFFFF
    for b in data:
        c = _TABLE[(c ^ b) & 0xFF] ^ (c >> 8)
    return c ^ 0xFFFFFFFF


def masked_crc(data: bytes) -> int:
    c = crc32c(data)
    return (((c >> 15) | (c << 17)) + 0xA282EAD8) & 0xFFFFFFFF


def records(path: str | Path) -> Iterator[bytes]:
    """The payloads of a TFRecord file, in order (uncompressed files: TFDS's default)."""
    path = Path(path)
    with open(path, "rb") as f:
        index = 0
        while True:
            head = f.read(12)
            if not head:
                return
            if len(head) < 12:
                raise TFRecordError(f"{path}: record {index} is cut off in its header ({len(head)} of 12 bytes)")
            (length,), (crc,) = struct.unpack("<Q", head[:8]), struct.unpack("<I", head[8:])
            if masked_crc(head[:8]) != crc:
                raise TFRecordError(f"{path}: record {index}: the length's CRC does not match (not a TFRecord file, "
                                    "or a compressed one: only uncompressed TFRecord is read)")
            payload = f.read(length)
            if len(payload) < length or len(f.read(4)) < 4:
                raise TFRecordError(f"{path}: record {index} is cut off ({len(payload)} of {length} bytes)")
            yield payload
            index += 1


def _varint(buf, pos: int) -> tuple[int, int]:
    result = shift = 0
    while True:
        b = buf[pos]
        pos += 1
        result |= (b & 0x7F) << shift
        if not b & 0x80:
            return result, pos
        shift += 7


def _fields(buf) -> Iterator[tuple[int, int, object]]:
    """(field number, wire type, value) of a protocol buffer message; length-delimited values as
    memoryview slices (no copy)."""
    pos, end = 0, len(buf)
    while pos < end:
        key, pos = _varint(buf, pos)
        number, wire = key >> 3, key & 7
        if wire == 0:
            value, pos = _varint(buf, pos)
        elif wire == 1:
            value, pos = buf[pos:pos + 8], pos + 8
        elif wire == 2:
            n, pos = _varint(buf, pos)
            value, pos = buf[pos:pos + n], pos + n
        elif wire == 5:
            value, pos = buf[pos:pos + 4], pos + 4
        else:
            raise TFRecordError(f"unsupported protocol buffer wire type {wire}")
        if pos > end:
            raise TFRecordError("a protocol buffer field runs past the end of its message")
        yield number, wire, value


def _feature(buf) -> list:
    """A ``tf.train.Feature``: its BytesList (bytes), FloatList (float) or Int64List (int) values."""
    for kind, _, body in _fields(buf):
        values = []
        for _, wire, v in _fields(body):
            if kind == 1:
                values.append(bytes(v))
            elif kind == 2:
                values.extend(struct.unpack(f"<{len(v) // 4}f", v) if wire == 2 else struct.unpack("<f", v))
            elif kind == 3:
                values.extend(_packed_int64(v) if wire == 2 else [_signed(v)])
        return values
    return []


def _packed_int64(buf) -> list[int]:
    out, pos = [], 0
    while pos < len(buf):
        v, pos = _varint(buf, pos)
        out.append(_signed(v))
    return out


def _signed(v: int) -> int:
    return v - (1 << 64) if v >= 1 << 63 else v


def example_features(payload: bytes, wanted=None) -> dict[str, list]:
    """The features of a serialised ``tf.train.Example``, only those named in ``wanted`` (all when
    None). Every feature name present is a key; the unwanted ones map to None."""
    out: dict[str, list | None] = {}
    for number, _, features in _fields(memoryview(payload)):
        if number != 1:
            continue
        for _, _, entry in _fields(features):
            key, value = "", None
            for n, _, v in _fields(entry):
                if n == 1:
                    key = bytes(v).decode("utf-8")
                elif n == 2:
                    value = v
            out[key] = _feature(value) if value is not None and (wanted is None or key in wanted) else None
    return out
