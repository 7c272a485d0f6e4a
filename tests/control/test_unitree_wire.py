"""The unitree_hg messages on the wire: CRC, packed codec, and samples of Unitree's own SDK.

The two .bin files are samples Unitree's C++ SDK2 (Cyclone DDS 0.10.2, `far-unitree-sdk`
0.1.8) wrote on `lo` and g1talk's reader took, header included: `lowcmd_unitree_sdk.bin` a
LowCmd_ of its `write_low_command` (q 0 .. 0.28 over the 29 motors, kp 40, kd 1),
`lowstate_unitree_sdk.bin` a LowState_ of its `publish_low_state` (tick 1234, q -1 .. 1,
quaternion 0.9, 0.1, 0.2, 0.3). `scripts/dds_peer_check.py` writes them again.
"""

from pathlib import Path

import numpy as np
import pytest

from control.unitree.codec import (
    CodecError,
    decode_lowcmd,
    decode_lowstate,
    encode,
    new_lowcmd,
    new_lowstate,
)
from control.unitree.crc import crc32_mpeg2, crc32_mpeg2_bitwise, struct_crc
from control.unitree.messages import LowCmd_, LowState_

DATA = Path(__file__).parent / "data"


def test_crc_check_value_and_bitwise_definition():
    assert crc32_mpeg2(b"123456789") == 0x0376E6E7  # the catalogue's check value
    rng = np.random.default_rng(0)
    for n in (0, 1, 7, 1000):
        data = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
        assert crc32_mpeg2(data) == crc32_mpeg2_bitwise(data)


def test_struct_crc_rejects_partial_words():
    with pytest.raises(ValueError):
        struct_crc(b"\x00" * 6)


def test_unitree_sdk_lowcmd_sample():
    rec, crc_ok = decode_lowcmd((DATA / "lowcmd_unitree_sdk.bin").read_bytes())
    assert crc_ok
    np.testing.assert_allclose(rec["motor_cmd"]["q"][:29], np.linspace(0, 0.28, 29), atol=1e-6)
    assert np.all(rec["motor_cmd"]["kp"][:29] == 40.0) and np.all(rec["motor_cmd"]["mode"][:29] == 1)


def test_unitree_sdk_lowstate_sample():
    data = (DATA / "lowstate_unitree_sdk.bin").read_bytes()
    rec, crc_ok = decode_lowstate(data)
    assert crc_ok and int(rec["tick"]) == 1234
    np.testing.assert_allclose(rec["motor_state"]["q"][:29], np.linspace(-1, 1, 29), atol=1e-6)
    np.testing.assert_allclose(rec["imu_state"]["quaternion"], [0.9, 0.1, 0.2, 0.3], atol=1e-6)
    # The same bytes again from the decoded record: the codec writes what the SDK wrote.
    assert encode(rec.copy()) == data


def test_a_flipped_bit_fails_the_crc():
    data = bytearray((DATA / "lowcmd_unitree_sdk.bin").read_bytes())
    data[40] ^= 0x04
    assert not decode_lowcmd(bytes(data))[1]


def _random_lowcmd(rng):
    rec, msg = new_lowcmd(), LowCmd_()
    rec["mode_pr"], rec["mode_machine"] = msg.mode_pr, msg.mode_machine = 1, 5
    for field in ("q", "dq", "tau", "kp", "kd"):
        values = rng.normal(size=35).astype(np.float32)
        rec["motor_cmd"][field] = values
        for k, m in enumerate(msg.motor_cmd):
            setattr(m, field, float(values[k]))
    modes = rng.integers(0, 2, 35)
    rec["motor_cmd"]["mode"] = modes
    for k, m in enumerate(msg.motor_cmd):
        m.mode = int(modes[k])
    return rec, msg


def test_codec_matches_cyclonedds_serializer_lowcmd():
    rec, msg = _random_lowcmd(np.random.default_rng(1))
    data = encode(rec)
    msg.crc = int(rec["crc"])
    assert data == msg.serialize()
    back = LowCmd_.deserialize(data)
    assert back.motor_cmd[0].mode == int(rec["motor_cmd"]["mode"][0])
    assert back.motor_cmd[17].kd == pytest.approx(float(rec["motor_cmd"]["kd"][17]))


def test_codec_matches_cyclonedds_serializer_lowstate():
    rng = np.random.default_rng(2)
    rec = new_lowstate()
    rec["tick"], rec["mode_machine"] = 99, 5
    rec["imu_state"]["quaternion"] = [0.5, 0.5, 0.5, 0.5]
    rec["imu_state"]["temperature"] = 31
    rec["motor_state"]["mode"][0] = 1
    rec["motor_state"]["q"] = rng.normal(size=35).astype(np.float32)
    rec["wireless_remote"][:3] = [1, 2, 3]
    data = encode(rec)
    msg = LowState_.deserialize(data)
    assert msg.tick == 99 and msg.imu_state.temperature == 31 and msg.motor_state[0].mode == 1
    assert msg.motor_state[5].q == pytest.approx(float(rec["motor_state"]["q"][5]))
    assert msg.serialize() == data


def test_foreign_bytes_are_refused():
    with pytest.raises(CodecError):
        decode_lowstate(b"\x00\x00\x00\x00" + bytes(2088))  # big-endian header
    with pytest.raises(CodecError):
        decode_lowcmd(b"\x00\x01\x00\x00" + bytes(20))


@pytest.mark.slow
def test_unitree_sdk_peer_interoperates_both_ways():
    """scripts/dds_peer_check.py against Unitree's C++ SDK2 on Cyclone 0.10.2, in its own
    process: a type mismatch would crash the 0.10.2 peer, not this test run."""
    import json
    import subprocess
    import sys

    pytest.importorskip("unitree_interface")
    script = Path(__file__).parents[2] / "scripts" / "dds_peer_check.py"
    out = subprocess.run([sys.executable, str(script)], capture_output=True,
                         text=True, timeout=120, check=True)  # fmt: skip
    r = json.loads(out.stdout.strip().splitlines()[-1])
    assert r["peer_read_state_q0"] == pytest.approx(-0.5) and r["peer_read_mode_machine"] == 5
    assert r["lowcmd_received"] > 50 and r["lowcmd_crc_ok"] == r["lowcmd_received"]
    assert r["lowstate_received"] > 50 and r["lowstate_crc_ok"] == r["lowstate_received"]
    assert r["peer_accepted_q"] == pytest.approx(0.1) and r["bad_crc_refused"]
