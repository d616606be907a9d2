"""A deliberately plain, independent protobuf / proto-stream reader for the pbstream tests.

It shares no code with :mod:`ogm2pgbm_jax.pgbm.pbstream`: records are unpacked with
``gzip.decompress`` and messages parsed byte by byte into ``[(field, wire, value)]`` lists,
so the tests can check what the module writes (and what it reads from the real file) against
a second reading of the same bytes.
"""

from __future__ import annotations

import gzip
import math
import struct

MAGIC = bytes.fromhex("db01f55b7b1f1d7b")  # 0x7b1d1f7b5bf501db, little-endian


def read_stream(path) -> list[bytes]:
    raw = open(path, "rb").read()
    assert raw[:8] == MAGIC, "bad magic"
    out, pos = [], 8
    while pos < len(raw):
        (n,) = struct.unpack("<Q", raw[pos:pos + 8])
        out.append(gzip.decompress(raw[pos + 8:pos + 8 + n]))
        pos += 8 + n
    return out


def varint(buf: bytes, pos: int) -> tuple[int, int]:
    value, shift = 0, 0
    while True:
        byte = buf[pos]
        pos += 1
        value += (byte & 0x7F) * 2**shift
        shift += 7
        if byte < 128:
            return value % 2**64, pos


def parse(buf: bytes) -> list[tuple[int, int, object]]:
    """[(field number, wire type, value)]: int, 8 / 4 raw bytes or the bytes of a length field."""
    out, pos = [], 0
    buf = bytes(buf)
    while pos < len(buf):
        key, pos = varint(buf, pos)
        number, wire = divmod(key, 8)
        if wire == 0:
            value, pos = varint(buf, pos)
        elif wire == 1:
            value, pos = buf[pos:pos + 8], pos + 8
        elif wire == 2:
            n, pos = varint(buf, pos)
            value, pos = buf[pos:pos + n], pos + n
        elif wire == 5:
            value, pos = buf[pos:pos + 4], pos + 4
        else:
            raise ValueError(f"wire type {wire}")
        out.append((number, wire, value))
    return out


def values(buf: bytes, number: int) -> list:
    return [v for n, _, v in parse(buf) if n == number]


def one(buf: bytes, number: int, default=None):
    found = values(buf, number)
    return found[-1] if found else default


def as_double(raw, default: float = 0.0) -> float:
    return default if raw is None else struct.unpack("<d", raw)[0]


def as_int32(v, default: int = 0) -> int:
    if v is None:
        return default
    v %= 2**32
    return v - 2**32 if v >= 2**31 else v


def packed(buf: bytes) -> list[int]:
    out, pos = [], 0
    while pos < len(buf):
        v, pos = varint(buf, pos)
        out.append(v)
    return out


def rigid2d(buf: bytes) -> tuple[float, float, float]:
    """(x, y, yaw) of a Rigid3d message."""
    t = one(buf, 1, b"")
    r = one(buf, 2, b"")
    x, y = as_double(one(t, 1)), as_double(one(t, 2))
    qx, qy, qz, qw = (as_double(one(r, k)) for k in (1, 2, 3, 4))
    return x, y, math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
