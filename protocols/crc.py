"""CRC-8/SAE-J1850 and the end-to-end CRC of every rover-hil CAN frame.

CRC-8/SAE-J1850: width 8, polynomial 0x1D, initial value 0xFF, final XOR 0xFF, input and
output not reflected; check value (CRC of the ASCII bytes ``b"123456789"``) 0x4B. This is the
CRC of the AUTOSAR E2E profile 1 family.

The frame CRC (byte 7 of every frame) covers a two-byte data ID, the 11-bit arbitration ID as
low byte then high byte, followed by data bytes 0-6. Putting the ID under the CRC catches a
frame whose identifier was corrupted into another of our identifiers (masquerade), which a CRC
over the payload alone would not.

Pure functions, no I/O. :func:`crc8_sae_j1850` is table driven (256 entries);
:func:`crc8_sae_j1850_bitwise` is the textbook shift register, kept as an independent
reference that the tests compare against the table.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Final

CRC8_POLY: Final = 0x1D
CRC8_INIT: Final = 0xFF
CRC8_XOR_OUT: Final = 0xFF
#: CRC-8/SAE-J1850 of ``b"123456789"`` (the catalogue check value).
CRC8_CHECK: Final = 0x4B


def _table_entry(byte: int) -> int:
    """Register value after shifting one byte through the MSB-first register."""
    reg = byte
    for _ in range(8):
        reg = ((reg << 1) ^ CRC8_POLY) & 0xFF if reg & 0x80 else (reg << 1) & 0xFF
    return reg


#: ``CRC8_TABLE[r ^ b]`` is the next register value for register ``r`` and input byte ``b``.
CRC8_TABLE: Final[tuple[int, ...]] = tuple(_table_entry(b) for b in range(256))


def crc8_sae_j1850(data: Iterable[int]) -> int:
    """CRC-8/SAE-J1850 of ``data`` (bytes, bytearray, memoryview of bytes or ints 0-255).

    Returns an int in 0..255.
    """
    table = CRC8_TABLE
    reg = CRC8_INIT
    for byte in data:
        reg = table[reg ^ byte]
    return reg ^ CRC8_XOR_OUT


def crc8_sae_j1850_bitwise(data: Iterable[int]) -> int:
    """The same CRC computed bit by bit, without the table (reference for tests)."""
    reg = CRC8_INIT
    for byte in data:
        reg ^= byte
        for _ in range(8):
            reg = ((reg << 1) ^ CRC8_POLY) & 0xFF if reg & 0x80 else (reg << 1) & 0xFF
    return reg ^ CRC8_XOR_OUT


def data_id_bytes(arbitration_id: int) -> bytes:
    """The two data-ID bytes that precede the payload under the frame CRC: ID low, ID high."""
    return bytes((arbitration_id & 0xFF, (arbitration_id >> 8) & 0xFF))


def _register_after_id(arbitration_id: int) -> int:
    reg = CRC8_INIT
    for byte in data_id_bytes(arbitration_id):
        reg = CRC8_TABLE[reg ^ byte]
    return reg


#: CRC register after the two data-ID bytes, for every 11-bit identifier (hot-path shortcut:
#: the frame CRC then costs seven table look-ups).
_REGISTER_AFTER_ID: Final[tuple[int, ...]] = tuple(_register_after_id(i) for i in range(0x800))


def frame_crc(arbitration_id: int, data: bytes | bytearray | memoryview) -> int:
    """CRC of one frame: over ``data_id_bytes(arbitration_id)`` then ``data[0:7]``.

    ``arbitration_id`` is an 11-bit standard identifier (0..0x7FF); ``data`` holds at least the
    seven payload bytes (an eighth byte, the CRC itself, is ignored). Returns 0..255, the value
    that goes into (or is expected in) data byte 7.
    """
    if 0 <= arbitration_id < 0x800:
        reg = _REGISTER_AFTER_ID[arbitration_id]
    else:
        reg = _register_after_id(arbitration_id)
    table = CRC8_TABLE
    if (type(data) is bytes or type(data) is bytearray) and len(data) >= 7:
        # The hot path (every received frame): the seven look-ups unrolled, without the slice
        # copy and the loop below (a third less time), the same result.
        reg = table[reg ^ data[0]]
        reg = table[reg ^ data[1]]
        reg = table[reg ^ data[2]]
        reg = table[reg ^ data[3]]
        reg = table[reg ^ data[4]]
        reg = table[reg ^ data[5]]
        return table[reg ^ data[6]] ^ CRC8_XOR_OUT
    for byte in bytes(data[0:7]):
        reg = table[reg ^ byte]
    return reg ^ CRC8_XOR_OUT
