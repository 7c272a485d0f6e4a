"""Packed XCDR1 encoding of LowCmd_ and LowState_: the bytes on the wire, as numpy records.

cyclonedds' IdlStruct (de)serializer costs 0.35 ms per LowCmd_ and 0.6 ms per LowState_ in
Python, a third of a 500 Hz period. These messages are final structs of 1-, 2- and 4-byte
fields, so a numpy structured dtype holds the C struct and reads and writes it in microseconds.
The C struct is what the CRC covers. The CDR body differs from it in one place: CDR does not
align a nested struct, so the first motor slot's `mode` byte follows the preceding field
directly (LowCmd_: at 2, not 4; LowState_: at 70, not 72) and its floats start 4 bytes earlier;
every later slot lines up again. `_to_cdr` / `_from_cdr` move that one byte. A sample on the
wire is a 4-byte encapsulation header (`00 01 00 00`: plain CDR, little-endian) and the body.

`LOWCMD_DTYPE` and `LOWSTATE_DTYPE` are the structs; `new_lowcmd()` / `new_lowstate()` give a
zeroed record to fill, `encode(record)` stamps its CRC and returns the sample's bytes, and
`decode_lowcmd(data)` / `decode_lowstate(data)` return a read-only record and whether its CRC
holds. tests/control/test_unitree_wire.py checks both against cyclonedds' own serializer.
"""

from __future__ import annotations

import numpy as np

from control.errors import UserError
from control.unitree.crc import struct_crc
from control.unitree.messages import NUM_MOTORS

HEADER = b"\x00\x01\x00\x00"  # CDR_LE, options 0
_LE_HEADERS = (HEADER, b"\x00\x07\x00\x00")  # XCDR1 and XCDR2 plain LE: the same body here

MOTOR_CMD_DTYPE = np.dtype([
    ("mode", "u1"), ("_pad", "u1", 3), ("q", "<f4"), ("dq", "<f4"), ("tau", "<f4"),
    ("kp", "<f4"), ("kd", "<f4"), ("reserve", "<u4"),
])  # fmt: skip
MOTOR_STATE_DTYPE = np.dtype([
    ("mode", "u1"), ("_pad", "u1", 3), ("q", "<f4"), ("dq", "<f4"), ("ddq", "<f4"),
    ("tau_est", "<f4"), ("temperature", "<i2", 2), ("vol", "<f4"), ("sensor", "<u4", 2),
    ("motorstate", "<u4"), ("reserve", "<u4", 4),
])  # fmt: skip
IMU_DTYPE = np.dtype([
    ("quaternion", "<f4", 4), ("gyroscope", "<f4", 3), ("accelerometer", "<f4", 3),
    ("rpy", "<f4", 3), ("temperature", "<i2"), ("_pad", "u1", 2),
])  # fmt: skip
LOWCMD_DTYPE = np.dtype([
    ("mode_pr", "u1"), ("mode_machine", "u1"), ("_pad", "u1", 2),
    ("motor_cmd", MOTOR_CMD_DTYPE, NUM_MOTORS), ("reserve", "<u4", 4), ("crc", "<u4"),
])  # fmt: skip
LOWSTATE_DTYPE = np.dtype([
    ("version", "<u4", 2), ("mode_pr", "u1"), ("mode_machine", "u1"), ("_pad", "u1", 2),
    ("tick", "<u4"), ("imu_state", IMU_DTYPE), ("motor_state", MOTOR_STATE_DTYPE, NUM_MOTORS),
    ("wireless_remote", "u1", 40), ("reserve", "<u4", 4), ("crc", "<u4"),
])  # fmt: skip

# (offset of the first motor slot's mode byte in CDR, in the C struct)
_FIRST_SLOT = {LOWCMD_DTYPE: (2, 4), LOWSTATE_DTYPE: (70, 72)}


class CodecError(UserError):
    """A sample that is not a unitree_hg message of the expected size and encoding."""


def new_lowcmd() -> np.ndarray:
    """A zeroed LowCmd_ record (shape (), writable)."""
    return np.zeros((), LOWCMD_DTYPE)


def new_lowstate() -> np.ndarray:
    """A zeroed LowState_ record with an identity IMU quaternion."""
    rec = np.zeros((), LOWSTATE_DTYPE)
    rec["imu_state"]["quaternion"][0] = 1.0
    return rec


def _to_cdr(c: bytes, dtype: np.dtype) -> bytes:
    cdr, cs = _FIRST_SLOT[dtype]
    return c[:cdr] + c[cs : cs + 1] + b"\0" + c[cs + 4 :]


def _from_cdr(body: bytes, dtype: np.dtype) -> bytes:
    cdr, cs = _FIRST_SLOT[dtype]
    return body[:cdr] + bytes(cs - cdr) + body[cdr : cdr + 1] + b"\0\0\0" + body[cdr + 2 :]


def encode(record: np.ndarray) -> bytes:
    """The sample bytes of a LowCmd_ or LowState_ record, its `crc` field stamped first."""
    record["crc"] = struct_crc(record.tobytes())
    return HEADER + _to_cdr(record.tobytes(), record.dtype)


def _decode(data: bytes, dtype: np.dtype, name: str) -> tuple[np.ndarray, bool]:
    size = 4 + dtype.itemsize - 4  # header + CDR body (4 bytes shorter than the C struct)
    if len(data) < size or bytes(data[:4]) not in _LE_HEADERS:
        raise CodecError(f"not a little-endian {name} sample ({len(data)} bytes, "
                         f"header {bytes(data[:4]).hex()})")  # fmt: skip
    body = _from_cdr(bytes(data[4:size]), dtype)
    rec = np.frombuffer(body, dtype).reshape(())
    return rec, int(rec["crc"]) == struct_crc(body)


def decode_lowcmd(data: bytes) -> tuple[np.ndarray, bool]:
    """(read-only LowCmd_ record, CRC holds) of a sample's bytes."""
    return _decode(data, LOWCMD_DTYPE, "LowCmd_")


def decode_lowstate(data: bytes) -> tuple[np.ndarray, bool]:
    """(read-only LowState_ record, CRC holds) of a sample's bytes."""
    return _decode(data, LOWSTATE_DTYPE, "LowState_")
