"""The 500 Hz command loop in a process of its own, and the shared memory it talks through.

Python threads share one interpreter lock: in the process that runs the LLM, the speech and the
gesture models, a C call that holds the lock for a few hundred milliseconds (measured: up to
0.3 s) would stall a 500 Hz thread and trip the robot's command timeout. So the loop that
answers every LowState runs in its own process (`run_command_loop`, started by
control.unitree.bridge as a fresh interpreter) and shares with the controller process one block
of shared memory (`LINK_DTYPE`):

- the newest LowState whose CRC held (the C struct bytes) and when it arrived,
- the 50 Hz motor targets the controller wants held (q*, dq*, tau_ff, kp, kd),
- the watchdog's verdict (fault, reason, when it damped) and the counters.

Each side writes its part under a sequence number (odd while writing), and the reader copies
until it sees the same even number before and after, a bounded number of times (a writer
killed mid-write leaves the number odd: the command loop then holds the last complete
targets, and the controller's own watchdog notices the dead process). The scheme
relies on stores becoming visible in order, which x86 guarantees; on an ARM computer (the
G1's own) numpy gives no memory barrier, and a torn LowState would fail its CRC check.

The loop's watchdog damps every motor (kp 0, kd `damping_kd`) for good when the state is older
than `state_timeout_s`, after `crc_storm` bad states in a row, on a non-finite joint, on a fall
(pelvis tilt > 45 deg), when the controller stops renewing its targets for `controller_timeout_s`
or when the controller process is gone; and on `stop`. The loop asks for real-time scheduling
(SCHED_FIFO) and runs at normal priority where that is not allowed (`realtime` says which).
"""

from __future__ import annotations

import os
import time
from dataclasses import asdict

import numpy as np

from control.joints import NUM_JOINTS
from control.safety import SafetyConfig
from control.sim import FALL_TILT_DEG
from control.unitree.codec import LOWSTATE_DTYPE, CodecError, decode_lowstate, encode, new_lowcmd
from control.unitree.messages import LOWCMD_TOPIC, LOWSTATE_TOPIC, MODE_PR, MOTOR_ENABLE

CONTROLLER_TIMEOUT_S = 0.5  # targets not renewed this long: the controller process hangs

LINK_DTYPE = np.dtype([
    ("state_seq", "<u8"), ("state", "u1", LOWSTATE_DTYPE.itemsize), ("state_ns", "<i8"),
    ("targets_seq", "<u8"), ("q", "<f4", NUM_JOINTS), ("dq", "<f4", NUM_JOINTS),
    ("tau", "<f4", NUM_JOINTS), ("kp", "<f4", NUM_JOINTS), ("kd", "<f4", NUM_JOINTS),
    ("active", "u1"), ("stop", "u1"), ("fault", "u1"), ("reason", "S160"),
    ("damped_at_ns", "<i8"), ("states", "<u8"), ("commands", "<u8"), ("crc_errors", "<u8"),
    ("realtime", "u1"),
])  # fmt: skip


SEQLOCK_WAIT_S = 0.05
SEQLOCK_MIN_TRIES = 10
PARENT_GONE_DAMPING_S = 1.0  # the loop damps this long after the controller died, then ends


class LinkTorn(RuntimeError):
    """A part of the shared block stayed half-written (its writer died mid-write)."""


class Link:
    """One side's view of the shared block (`create` in the controller, `attach` in the loop)."""

    def __init__(self, shm, owner: bool):
        self.shm, self.owner = shm, owner
        self.block = np.ndarray((), LINK_DTYPE, buffer=shm.buf)

    @classmethod
    def create(cls) -> Link:
        from multiprocessing import shared_memory

        shm = shared_memory.SharedMemory(create=True, size=LINK_DTYPE.itemsize)
        link = cls(shm, owner=True)
        link.block[()] = np.zeros((), LINK_DTYPE)
        return link

    @classmethod
    def attach(cls, name: str) -> Link:
        from multiprocessing import resource_tracker, shared_memory

        shm = shared_memory.SharedMemory(name=name)
        # Python 3.11 registers an attached block for removal at exit, as if this side owned it.
        resource_tracker.unregister(shm._name, "shared_memory")
        return cls(shm, owner=False)

    @property
    def name(self) -> str:
        return self.shm.name

    # ------------------------------------------------------------------ seqlock
    def _write(self, seq: str, fields: dict) -> None:
        b = self.block
        b[seq] += 1
        for key, value in fields.items():
            b[key] = value
        b[seq] += 1

    def _read(self, seq: str, keys: tuple[str, ...]) -> dict | None:
        """A consistent copy of `keys`, or None when the part stays torn (SEQLOCK_MIN_TRIES
        tries and SEQLOCK_WAIT_S).
        A reader that finds the part being written sleeps a little instead of spinning: the
        command loop runs at real-time priority and would otherwise keep a preempted writer
        from ever finishing (priority inversion)."""
        b = self.block
        deadline = time.perf_counter() + SEQLOCK_WAIT_S
        for attempt in range(1_000_000):
            s1 = int(b[seq])
            if not s1 % 2:
                out = {k: b[k].copy() for k in keys}
                if int(b[seq]) == s1:
                    return out
            # A sleep can last long on a loaded computer: give up only after several tries.
            if attempt >= SEQLOCK_MIN_TRIES and time.perf_counter() > deadline:
                return None
            time.sleep(20e-6)
        return None

    def put_state(self, c_struct: bytes) -> None:
        self._write("state_seq", {"state": np.frombuffer(c_struct, np.uint8),
                                  "state_ns": time.monotonic_ns()})  # fmt: skip

    def state(self) -> np.ndarray | None:
        """The newest LowState record (a copy), or None before the first."""
        if int(self.block["state_seq"]) == 0:
            return None
        copy = self._read("state_seq", ("state",))
        if copy is None:
            raise LinkTorn("the LowState in shared memory stayed torn")
        return np.frombuffer(copy["state"].tobytes(), LOWSTATE_DTYPE).reshape(())

    def put_targets(self, q, dq, tau, kp, kd) -> None:
        self._write("targets_seq", {"q": q, "dq": dq, "tau": tau, "kp": kp, "kd": kd, "active": 1})

    def targets(self) -> dict | None:
        """The newest complete targets; None before the first, or while they stay torn."""
        if not int(self.block["active"]):
            return None
        return self._read("targets_seq", ("q", "dq", "tau", "kp", "kd"))

    # ------------------------------------------------------------------ verdict
    @property
    def fault(self) -> str | None:
        return self.block["reason"].item().decode() if int(self.block["fault"]) else None

    def trip(self, why: str) -> None:
        if not int(self.block["fault"]):
            self.block["reason"] = why.encode()[:160]
            self.block["damped_at_ns"] = time.monotonic_ns()
            self.block["fault"] = 1

    def close(self) -> None:
        self.shm.close()
        if self.owner:
            try:
                self.shm.unlink()
            except FileNotFoundError:
                pass


def _finite(state: np.ndarray) -> bool:
    imu, ms = state["imu_state"], state["motor_state"][:NUM_JOINTS]
    return bool(all(np.all(np.isfinite(x)) for x in (imu["quaternion"], imu["gyroscope"],
                                                      imu["accelerometer"], ms["q"], ms["dq"])))


def _tilt_deg(state: np.ndarray) -> float:
    q = state["imu_state"]["quaternion"].astype(np.float64)
    up = 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2]) / max(float(q @ q), 1e-12)  # R[2, 2]
    return float(np.degrees(np.arccos(np.clip(up, -1.0, 1.0))))


class CommandLoop:
    """The loop of the module docstring, inside the command process."""

    def __init__(self, link: Link, channel, safety: SafetyConfig, parent_pid: int):
        self.link, self.safety, self.parent = link, safety, parent_pid
        self.reader = channel.reader(LOWSTATE_TOPIC)
        self.writer = channel.writer(LOWCMD_TOPIC)
        self.cmd = new_lowcmd()
        self.cmd["mode_pr"] = MODE_PR
        self.bad_run = 0
        self.state_t: float | None = None
        self.targets_seq = 0
        self.targets_t = time.perf_counter()
        self.last_targets: dict | None = None

    def run(self) -> None:
        """Answer states until stopped; any error damps the robot before it propagates."""
        try:
            self._run()
        except BaseException as exc:
            self.link.trip(f"command process failed: {exc!r}"[:160])
            self._damp_for(0.3)
            raise

    def _run(self) -> None:
        b = self.link.block
        end_at = None
        while True:
            self.reader.wait(0.005)
            states = self._take()
            fresh = states[-1] if states else None
            now = time.perf_counter()
            if fresh is not None:
                self.state_t = now
            self._watch(now, fresh)
            # One LowCmd answers each LowState, also when two arrive together (a robot sim
            # catching up after a late step), as the robot's drivers expect one per period.
            for state in states or ([None] if self.link.fault is not None else []):
                self._send(state)
            if int(b["stop"]) and end_at is None:
                self.link.trip("stopped")
                end_at = now + 0.1  # damping sent for 0.1 s, then done
            if os.getppid() != self.parent and end_at is None:
                self.link.trip("the controller process is gone")
                end_at = now + PARENT_GONE_DAMPING_S
            if end_at is not None and now > end_at:
                return

    def _damp_for(self, seconds: float) -> None:
        """Send damping at 500 Hz for `seconds`, whatever else failed."""
        t_end = time.perf_counter() + seconds
        while time.perf_counter() < t_end:
            try:
                self._send(None)
            except Exception:  # the writer itself is broken: nothing more to send with
                return
            time.sleep(0.002)

    def _take(self) -> list[np.ndarray]:
        """The valid LowStates waiting, oldest first; the newest goes to the controller."""
        fresh = []
        for data in self.reader.take():
            try:
                rec, ok = decode_lowstate(data)
            except CodecError:  # not a LowState of this size and encoding
                ok = False
            if not ok:
                self.link.block["crc_errors"] += 1
                self.bad_run += 1
                continue
            self.bad_run = 0
            fresh.append(rec)
        if fresh:
            self.link.put_state(fresh[-1].tobytes())
            self.link.block["states"] += len(fresh)
        return fresh

    def _watch(self, now: float, fresh: np.ndarray | None) -> None:
        link, s = self.link, self.safety
        if link.fault is not None or self.state_t is None:
            return
        seq = int(link.block["targets_seq"])
        if seq != self.targets_seq:
            self.targets_seq, self.targets_t = seq, now
        commanding = bool(int(link.block["active"]))
        if commanding and now - self.state_t > s.state_timeout_s:
            # Before the first target nothing is commanded: a late state harms nothing then.
            tick = int(self.link.state()["tick"])
            link.trip(f"no LowState for {1e3 * (now - self.state_t):.0f} ms (last tick {tick})")
        elif self.bad_run >= s.crc_storm:
            link.trip(f"{self.bad_run} LowStates in a row failed their CRC")
        elif fresh is not None and not _finite(fresh):
            link.trip("the robot reported a non-finite value")
        elif commanding and fresh is not None and _tilt_deg(fresh) > FALL_TILT_DEG:
            link.trip(f"the robot fell (pelvis tilted {_tilt_deg(fresh):.0f} deg)")
        elif commanding and now - self.targets_t > CONTROLLER_TIMEOUT_S:
            link.trip(f"the controller renewed no target for {now - self.targets_t:.1f} s")

    def _send(self, state: np.ndarray | None) -> None:
        mc, n = self.cmd["motor_cmd"], NUM_JOINTS
        if self.link.fault is not None:
            mc["mode"][:n] = MOTOR_ENABLE
            for key in ("q", "dq", "tau", "kp"):
                mc[key][:n] = 0.0
            mc["kd"][:n] = self.safety.damping_kd
        else:
            t = self.link.targets()
            if t is None:
                t = self.last_targets  # torn this once (the writer mid-write): hold the last
            if t is None:
                return  # not started: nothing is commanded before the first step
            self.last_targets = t
            mc["mode"][:n] = MOTOR_ENABLE
            for key in ("q", "dq", "tau", "kp", "kd"):
                mc[key][:n] = t[key]
        if state is not None:
            self.cmd["mode_machine"] = state["mode_machine"]
            self.cmd["reserve"][0] = state["tick"]
        self.writer.write(encode(self.cmd))
        self.link.block["commands"] += 1


def run_command_loop(link_name: str, interface: str, domain: int, safety: dict,
                     parent_pid: int) -> None:  # fmt: skip
    """The command process's work (`python -m control.unitree.link`, see `start_command_loop`)."""
    from control.unitree.channel import Channel, DdsConfig

    link = Link.attach(link_name)
    link.block["realtime"] = realtime_priority()
    try:
        channel = Channel(DdsConfig(interface, domain))
        CommandLoop(link, channel, SafetyConfig(**safety), parent_pid).run()
    except Exception as exc:  # the controller reads the reason; the robot times out and damps
        link.trip(f"command process failed: {exc}")
        raise
    finally:
        link.close()


REALTIME_PRIORITY = 10  # SCHED_FIFO: above every normal thread, below the kernel's own


def realtime_priority() -> int:
    """Ask for real-time scheduling, as robot control loops do; 1 when granted (root, or
    CAP_SYS_NICE / an rtprio limit), 0 when not (the loop then runs at normal priority)."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(REALTIME_PRIORITY))
        return 1
    except (AttributeError, OSError):
        return 0


def start_command_loop(link: Link, interface: str, domain: int, safety: SafetyConfig):
    """The command process for `link`: a fresh interpreter running this module (no fork of a
    process that holds models and threads, no re-import of the caller's main script)."""
    import json
    import subprocess
    import sys

    args = [sys.executable, "-m", "control.unitree.link", link.name, interface, str(domain),
            json.dumps(asdict(safety)), str(os.getpid())]  # fmt: skip
    return subprocess.Popen(args, stdin=subprocess.DEVNULL)


if __name__ == "__main__":
    import json
    import sys

    name, iface, dom, safety_json, ppid = sys.argv[1:6]
    run_command_loop(name, iface, int(dom), json.loads(safety_json), int(ppid))
