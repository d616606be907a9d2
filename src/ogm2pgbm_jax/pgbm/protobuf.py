"""The protobuf wire format, read and written by hand (no ``protobuf`` package, no generated
code): varints, packed varints, a read-only :class:`Message` view of one encoded message and
a :class:`MessageWriter` that builds one.  Used for Cartographer's ``.pbstream`` files
(:mod:`.pbstream`); errors are :class:`~ogm2pgbm_jax.errors.MapError` naming where."""

from __future__ import annotations

import struct
from typing import Any

import numpy as np

from ..errors import MapError

# Wire types.
_WIRE_VARINT, _WIRE_FIXED64, _WIRE_LEN, _WIRE_FIXED32 = 0, 1, 2, 5
_MASK64 = (1 << 64) - 1
_ZERO8 = bytes(8)
_ZERO4 = bytes(4)

__all__ = ["Message", "MessageWriter", "decode_packed_varints", "encode_packed_varints",
           "encode_varint"]


def encode_varint(value: int) -> bytes:
    """One base-128 varint; negative values as their 64-bit two's complement (10 bytes),
    which is how protobuf writes negative ``int32`` / ``int64``."""
    value = int(value) & _MASK64
    out = bytearray()
    while value >= 0x80:
        out.append((value & 0x7F) | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


def encode_packed_varints(values: Any) -> bytes:
    """The body of a packed repeated varint field, vectorised.

    Signed integers are written as 64-bit two's complement (protobuf ``int32`` / ``int64``).
    """
    v = np.asarray(values)
    if v.size == 0:
        return b""
    if v.dtype.kind == "i":
        v = v.astype(np.int64).ravel().view(np.uint64)
    elif v.dtype.kind in "ub":
        v = v.astype(np.uint64).ravel()
    else:
        raise TypeError(f"packed varints must be integers, got dtype {v.dtype}")
    nbytes = np.ones(v.shape, np.int64)
    for k in range(1, 10):
        nbytes += v >= np.uint64(1 << (7 * k))
    starts = np.cumsum(nbytes) - nbytes
    out = np.empty(int(nbytes.sum()), np.uint8)
    for j in range(10):
        sel = np.flatnonzero(nbytes > j)
        if not len(sel):
            break
        byte = ((v[sel] >> np.uint64(7 * j)) & np.uint64(0x7F)).astype(np.uint8)
        out[starts[sel] + j] = byte | ((nbytes[sel] > j + 1).astype(np.uint8) << 7)
    return out.tobytes()


def decode_packed_varints(data: Any, where: str = "protobuf") -> np.ndarray:
    """(n,) uint64 values of a packed repeated varint field, vectorised.

    Raises :class:`MapError` (prefixed with ``where``) if the data ends inside a varint or a
    varint is longer than 10 bytes.  Reinterpret with ``.view(np.int64)`` for signed fields.
    """
    b = np.frombuffer(data, np.uint8)
    if not len(b):
        return np.zeros(0, np.uint64)
    if b[-1] & 0x80:
        raise MapError(f"{where}: packed varints end inside a varint (truncated)")
    ends = np.flatnonzero(b < 0x80)
    starts = np.empty_like(ends)
    starts[0] = 0
    starts[1:] = ends[:-1] + 1
    lengths = ends - starts + 1
    if lengths.max() > 10:
        raise MapError(f"{where}: varint longer than 10 bytes in a packed field")
    if lengths.max() == 1:
        return b.astype(np.uint64)
    position = np.arange(len(b)) - np.repeat(starts, lengths)
    parts = (b & 0x7F).astype(np.uint64) << (7 * position).astype(np.uint64)
    # The 7-bit groups do not overlap, so their sum is their bitwise or.
    return np.add.reduceat(parts, starts)


def _read_varint(buf: memoryview, pos: int, end: int, where: str) -> tuple[int, int]:
    result = shift = 0
    start = pos
    while True:
        if pos >= end:
            raise MapError(f"{where}: data ends inside a varint at byte {start} (truncated)")
        b = buf[pos]
        pos += 1
        result |= (b & 0x7F) << shift
        if b < 0x80:
            return result & _MASK64, pos
        shift += 7
        if shift >= 70:
            raise MapError(f"{where}: varint longer than 10 bytes at byte {start}")


def _parse_fields(buf: memoryview, where: str) -> dict[int, list[tuple[int, Any]]]:
    """Field number -> [(wire type, value)] in file order; varints as int, the other wire
    types as memoryview slices of ``buf`` (no copies)."""
    fields: dict[int, list[tuple[int, Any]]] = {}
    pos, end = 0, len(buf)
    while pos < end:
        start = pos
        b = buf[pos]
        if b < 0x80:
            key, pos = b, pos + 1
        else:
            key, pos = _read_varint(buf, pos, end, where)
        number, wire = key >> 3, key & 7
        if number == 0 or number >= 1 << 29:
            raise MapError(f"{where}: invalid field number {number} at byte {start}")
        if wire == _WIRE_VARINT:
            if pos < end and buf[pos] < 0x80:
                value, pos = buf[pos], pos + 1
            else:
                value, pos = _read_varint(buf, pos, end, where)
        elif wire == _WIRE_LEN:
            if pos < end and buf[pos] < 0x80:
                length, pos = buf[pos], pos + 1
            else:
                length, pos = _read_varint(buf, pos, end, where)
            if length > end - pos:
                raise MapError(f"{where}: field {number} at byte {start} claims {length} bytes, "
                               f"only {end - pos} remain (truncated or not protobuf)")
            value, pos = buf[pos:pos + length], pos + length
        elif wire == _WIRE_FIXED64:
            if pos + 8 > end:
                raise MapError(f"{where}: field {number} at byte {start}: fixed64 truncated")
            value, pos = buf[pos:pos + 8], pos + 8
        elif wire == _WIRE_FIXED32:
            if pos + 4 > end:
                raise MapError(f"{where}: field {number} at byte {start}: fixed32 truncated")
            value, pos = buf[pos:pos + 4], pos + 4
        else:  # 3, 4: groups (not used by Cartographer); 6, 7: invalid
            raise MapError(f"{where}: unsupported wire type {wire} of field {number} "
                           f"at byte {start} (not a Cartographer message)")
        entries = fields.get(number)
        if entries is None:
            fields[number] = [(wire, value)]
        else:
            entries.append((wire, value))
    return fields


class Message:
    """One decoded protobuf message: its fields by number, read on demand with a type.

    Parsing splits the message into fields (one level deep); the typed accessors check the
    wire type, decode the value and return the proto3 default for an absent field.  For a
    scalar field given more than once the last value wins (as in protobuf); fields nobody asks
    for (unknown fields) are simply never decoded.  Every error is a :class:`MapError`
    prefixed with ``where``.
    """

    __slots__ = ("data", "fields", "where")

    def __init__(self, data: bytes | bytearray | memoryview, where: str = "protobuf message"):
        self.where = where
        buf = data if isinstance(data, memoryview) else memoryview(data)
        if buf.format != "B" or buf.ndim != 1:
            buf = buf.cast("B")
        self.data = buf
        self.fields = _parse_fields(buf, where)

    def has(self, number: int) -> bool:
        return number in self.fields

    def _last(self, number: int, wire: int) -> Any:
        entries = self.fields.get(number)
        if not entries:
            return None
        got, value = entries[-1]
        if got != wire:
            raise MapError(f"{self.where}: field {number} has wire type {got}, expected {wire}")
        return value

    def uint(self, number: int, default: int = 0) -> int:
        v = self._last(number, _WIRE_VARINT)
        return default if v is None else v

    def int32(self, number: int, default: int = 0) -> int:
        v = self._last(number, _WIRE_VARINT)
        if v is None:
            return default
        v &= 0xFFFFFFFF
        return v - (1 << 32) if v >= 1 << 31 else v

    def int64(self, number: int, default: int = 0) -> int:
        v = self._last(number, _WIRE_VARINT)
        if v is None:
            return default
        return v - (1 << 64) if v >= 1 << 63 else v

    def bool(self, number: int, default: bool = False) -> bool:
        v = self._last(number, _WIRE_VARINT)
        return default if v is None else v != 0

    def double(self, number: int, default: float = 0.0) -> float:
        v = self._last(number, _WIRE_FIXED64)
        return default if v is None else struct.unpack("<d", v)[0]

    def float(self, number: int, default: float = 0.0) -> float:
        v = self._last(number, _WIRE_FIXED32)
        return default if v is None else struct.unpack("<f", v)[0]

    def bytes(self, number: int, default: bytes = b"") -> bytes:
        v = self._last(number, _WIRE_LEN)
        return default if v is None else bytes(v)

    def string(self, number: int, default: str = "") -> str:
        v = self._last(number, _WIRE_LEN)
        if v is None:
            return default
        try:
            return bytes(v).decode("utf-8")
        except UnicodeDecodeError:
            raise MapError(f"{self.where}: field {number} is not a UTF-8 string") from None

    def message(self, number: int) -> Message | None:
        """The sub-message, or None if absent (proto3 message fields have presence)."""
        v = self._last(number, _WIRE_LEN)
        return None if v is None else Message(v, self.where)

    def messages(self, number: int) -> list[Message]:
        """Every occurrence of a repeated message field, in order."""
        out = []
        for wire, value in self.fields.get(number, ()):
            if wire != _WIRE_LEN:
                raise MapError(f"{self.where}: field {number} has wire type {wire}, "
                               f"expected {_WIRE_LEN} (message)")
            out.append(Message(value, self.where))
        return out

    def repeated_varints(self, number: int) -> np.ndarray:
        """(n,) uint64: a repeated varint field, packed or not (parsers must accept both)."""
        parts = []
        for wire, value in self.fields.get(number, ()):
            if wire == _WIRE_LEN:
                parts.append(decode_packed_varints(value, self.where))
            elif wire == _WIRE_VARINT:
                parts.append(np.array([value], np.uint64))
            else:
                raise MapError(f"{self.where}: field {number} has wire type {wire}, "
                               "expected a (packed) varint")
        if not parts:
            return np.zeros(0, np.uint64)
        return parts[0] if len(parts) == 1 else np.concatenate(parts)

    def repeated_int32(self, number: int) -> np.ndarray:
        """(n,) int32 of a repeated ``int32`` field (negative values are 10-byte varints)."""
        return self.repeated_varints(number).view(np.int64).astype(np.int32)

    def repeated_fixed(self, number: int, dtype: str) -> np.ndarray:
        """A repeated ``double`` (``"<f8"``) or ``float`` (``"<f4"``) field, packed or not."""
        size, wire = (8, _WIRE_FIXED64) if np.dtype(dtype).itemsize == 8 else (4, _WIRE_FIXED32)
        parts = []
        for got, value in self.fields.get(number, ()):
            if got == _WIRE_LEN:
                if len(value) % size:
                    raise MapError(f"{self.where}: packed field {number} has {len(value)} bytes, "
                                   f"not a multiple of {size}")
            elif got != wire:
                raise MapError(f"{self.where}: field {number} has wire type {got}, "
                               f"expected {wire} or packed")
            parts.append(np.frombuffer(value, dtype))
        return np.concatenate(parts) if parts else np.zeros(0, dtype)


class MessageWriter:
    """Builds one protobuf message, fields in call order (write them in field-number order,
    as protobuf's serializers do).  Scalars equal to their proto3 default (0, 0.0, false,
    empty) are omitted unless ``keep_default``; sub-messages are always written (they have
    presence: an empty ``probability_grid_2d`` selects the oneof)."""

    __slots__ = ("_buf",)

    def __init__(self) -> None:
        self._buf = bytearray()

    def _key(self, number: int, wire: int) -> None:
        self._buf += encode_varint(number << 3 | wire)

    def varint(self, number: int, value: int, keep_default: bool = False) -> MessageWriter:
        """Any varint scalar: ``int32``, ``int64``, ``uint32``, ``uint64``, ``bool``, enum."""
        value = int(value)
        if value or keep_default:
            self._key(number, _WIRE_VARINT)
            self._buf += encode_varint(value)
        return self

    def double(self, number: int, value: float, keep_default: bool = False) -> MessageWriter:
        raw = struct.pack("<d", float(value))
        if raw != _ZERO8 or keep_default:  # -0.0 is not the default: written, as protobuf does
            self._key(number, _WIRE_FIXED64)
            self._buf += raw
        return self

    def float(self, number: int, value: float, keep_default: bool = False) -> MessageWriter:
        raw = struct.pack("<f", float(value))
        if raw != _ZERO4 or keep_default:
            self._key(number, _WIRE_FIXED32)
            self._buf += raw
        return self

    def bytes(self, number: int, data: bytes, keep_default: bool = False) -> MessageWriter:
        if data or keep_default:
            self._key(number, _WIRE_LEN)
            self._buf += encode_varint(len(data))
            self._buf += data
        return self

    def string(self, number: int, text: str) -> MessageWriter:
        return self.bytes(number, text.encode("utf-8"))

    def message(self, number: int, sub: MessageWriter | bytes) -> MessageWriter:
        return self.bytes(number, bytes(sub), keep_default=True)

    def packed_varints(self, number: int, values: Any) -> MessageWriter:
        return self.bytes(number, encode_packed_varints(values))

    def to_bytes(self) -> bytes:
        return bytes(self._buf)

    __bytes__ = to_bytes

    def __len__(self) -> int:
        return len(self._buf)
