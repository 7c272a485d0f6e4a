"""g1talk's unitree_hg bridge against Unitree's own stack: the C++ SDK2 on Cyclone DDS 0.10.2.

The peer is `far-unitree-sdk` (`unitree_interface`, a dev dependency): Unitree's SDK2 with its
own Cyclone 0.10.2, a different DDS implementation version from g1talk's cyclonedds 11. Both
directions are checked on `lo`:

- as the robot: g1talk publishes LowState_, the SDK's controller interface reads it (the SDK
  checks the CRC) and writes LowCmd_, which g1talk decodes with its CRC;
- as the controller: the SDK publishes LowState_ (as a simulator bridge would), g1talk decodes
  it; g1talk writes LowCmd_, the SDK reads it, and a LowCmd_ with a corrupted CRC is refused
  (the SDK logs "CRC Error"; its q* never becomes the corrupted command's 0.7).

Prints one JSON line. `--vectors DIR` also writes one sample of each direction (the test
vectors of tests/control/test_unitree_wire.py).

    python scripts/dds_peer_check.py [--domain 0] [--vectors tests/control/data]
"""

from __future__ import annotations

import argparse
import json
import threading
import time
from pathlib import Path

import numpy as np
import unitree_interface as sdk

from control.unitree.channel import Channel, DdsConfig
from control.unitree.codec import decode_lowcmd, decode_lowstate, encode, new_lowcmd, new_lowstate
from control.unitree.messages import LOWCMD_TOPIC, LOWSTATE_TOPIC


def _collect(reader, decode, send, times: int, period: float, keep: Path | None
             ) -> tuple[int, int]:  # fmt: skip
    """`send()` `times` times, `period` s apart, taking what arrives meanwhile: (samples
    received, samples whose CRC held); the last sample is written to `keep` when given."""
    got = good = 0
    last = None
    for _ in range(times):
        send()
        time.sleep(period)
        for data in reader.take():
            got += 1
            good += decode(data)[1]
            last = data
    if keep is not None and last is not None:
        keep.write_bytes(bytes(last))
    return got, good


def _as_robot(channel: Channel, peer, vectors: Path | None) -> dict:
    writer, reader = channel.writer(LOWSTATE_TOPIC), channel.reader(LOWCMD_TOPIC)
    stop = threading.Event()

    def publish():
        state, k = new_lowstate(), 0
        state["mode_machine"] = 5
        state["motor_state"]["q"][:29] = np.linspace(-0.5, 0.5, 29)
        while not stop.is_set():
            state["tick"] = k
            writer.write(encode(state))
            k += 1
            time.sleep(0.002)

    thread = threading.Thread(target=publish, daemon=True)
    thread.start()
    t0 = time.perf_counter()
    seen = peer.read_low_state()
    while time.perf_counter() - t0 < 3.0 and int(seen.mode_machine) != 5:  # until discovered
        time.sleep(0.05)
        seen = peer.read_low_state()
    cmd = peer.create_zero_command()
    cmd.q_target, cmd.kp, cmd.kd = list(np.linspace(0, 0.28, 29)), [40.0] * 29, [1.0] * 29
    got, good = _collect(reader, decode_lowcmd, lambda: peer.write_low_command(cmd), 200, 0.002,
                         vectors and vectors / "lowcmd_unitree_sdk.bin")  # fmt: skip
    stop.set()
    thread.join()
    return {"peer_read_state_q0": round(float(seen.motor.q[0]), 4),
            "peer_read_mode_machine": int(seen.mode_machine),
            "lowcmd_received": got, "lowcmd_crc_ok": good}  # fmt: skip


def _as_controller(channel: Channel, peer, vectors: Path | None) -> dict:
    reader, writer = channel.reader(LOWSTATE_TOPIC), channel.writer(LOWCMD_TOPIC)
    state = sdk.LowState(29)
    state.tick, state.mode_machine = 1234, 5
    motors = state.motor
    motors.q = list(np.linspace(-1, 1, 29))
    state.motor = motors
    imu = state.imu
    imu.quat, imu.omega, imu.accel = [0.9, 0.1, 0.2, 0.3], [0.1, 0.2, 0.3], [0.0, 0.0, 9.8]
    state.imu = imu
    got, good = _collect(reader, decode_lowstate, lambda: peer.publish_low_state(state), 100,
                         0.003, vectors and vectors / "lowstate_unitree_sdk.bin")  # fmt: skip
    cmd = new_lowcmd()
    mc = cmd["motor_cmd"]
    mc["q"][:29], mc["kp"][:29], mc["mode"][:29] = 0.1, 50.0, 1
    t0 = time.perf_counter()
    accepted = 0.0
    while time.perf_counter() - t0 < 3.0 and abs(accepted - 0.1) > 1e-6:  # until discovered
        writer.write(encode(cmd))
        time.sleep(0.002)
        accepted = list(peer.read_incoming_command().q_target)[0]
    bad = new_lowcmd()
    bad["motor_cmd"]["q"][:29] = 0.7
    data = bytearray(encode(bad))
    data[-1] ^= 0xFF
    for _ in range(50):
        writer.write(bytes(data))
        time.sleep(0.002)
    after_bad = list(peer.read_incoming_command().q_target)[0]
    return {"lowstate_received": got, "lowstate_crc_ok": good,
            "peer_accepted_q": round(accepted, 4), "peer_q_after_bad_crc": round(after_bad, 4),
            "bad_crc_refused": abs(after_bad - 0.7) > 1e-6}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    # The SDK's interface joins domain 0 (the robot's); the check runs there too.
    parser.add_argument("--domain", type=int, default=0)
    parser.add_argument("--vectors", type=Path, default=None)
    args = parser.parse_args()
    config = DdsConfig("lo", args.domain)
    channel = Channel(config)
    peer = sdk.UnitreeInterface.create_g1("lo", sdk.MessageType.HG, dds_config=config.xml())
    result = {"peer": "far-unitree-sdk 0.1.8 (Unitree SDK2, Cyclone DDS 0.10.2)",
              **_as_robot(channel, peer, args.vectors),
              **_as_controller(channel, peer, args.vectors)}  # fmt: skip
    print(json.dumps(result))


if __name__ == "__main__":
    main()
