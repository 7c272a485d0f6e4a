"""The CRC Unitree's SDK puts in LowCmd_ / LowState_: CRC-32/MPEG-2 over the C struct's words.

The SDK runs the MPEG-2 CRC (polynomial 0x04C11DB7, initial value 0xFFFFFFFF, no reflection, no
final xor) over the message's 32-bit words, most significant bit first, up to and excluding the
`crc` field. On a little-endian machine a word's bytes sit least significant first, so each
4-byte group is reversed before the CRC runs over the bytes.

zlib's CRC-32 is the same polynomial reflected, with a final xor. Reflecting every input byte
and the result turns one into the other, which gives the MPEG-2 CRC at C speed (a few
microseconds per message; a Python bit loop takes milliseconds). `crc32_mpeg2_bitwise` is the
plain definition the tests check the fast one against.
"""

from __future__ import annotations

import binascii

import numpy as np

_REFLECT_BYTE = bytes(int(f"{b:08b}"[::-1], 2) for b in range(256))
_POLY = 0x04C11DB7


def _reflect32(x: int) -> int:
    return int(f"{x:032b}"[::-1], 2)


def crc32_mpeg2(data: bytes) -> int:
    """CRC-32/MPEG-2 of `data` (check value: b"123456789" -> 0x0376E6E7)."""
    return _reflect32(binascii.crc32(data.translate(_REFLECT_BYTE)) ^ 0xFFFFFFFF)


def crc32_mpeg2_bitwise(data: bytes) -> int:
    """The same CRC, one bit at a time: the definition, for tests."""
    crc = 0xFFFFFFFF
    for byte in data:
        crc ^= byte << 24
        for _ in range(8):
            crc = ((crc << 1) ^ _POLY) & 0xFFFFFFFF if crc & 0x80000000 else (crc << 1) & 0xFFFFFFFF
    return crc


def struct_crc(body: bytes) -> int:
    """The SDK's CRC of a message whose C struct bytes (little-endian, `crc` field last) are
    `body`: the words before the crc field, each taken most significant byte first."""
    if len(body) % 4:
        raise ValueError(f"a struct's bytes come in 32-bit words, got {len(body)} bytes")
    words = np.frombuffer(body, dtype="<u4")[:-1]
    return crc32_mpeg2(words.astype(">u4").tobytes())
