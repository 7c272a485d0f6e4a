"""DDS participants on an explicit network interface and domain, with raw writers and readers.

`DdsConfig` names the interface and domain. The robot uses domain 0 on its wired interface;
Unitree's simulator and `g1talk robot sim` default to domain 1 on `lo`. The Cyclone XML it gives
pins the interface and turns multicast off with the local host as discovery peer on `lo`
(cyclonedds 11 would multicast there, Unitree's 0.10.x does not, so both sides must agree).

`Channel` opens one participant and the two low-level topics. `RawWriter.write(data)` hands
ready sample bytes (control.unitree.codec) to Cyclone; `RawReader` waits on a WaitSet and takes
raw samples. Both sit on cyclonedds' own C-layer calls, so no IdlStruct is built in the loop
(FACTS: Listeners lagged by up to 140 ms under load; a WaitSet keeps up at 500 Hz).
"""

from __future__ import annotations

import os
import threading
from dataclasses import dataclass

from control.errors import UserError

DEFAULT_SIM_DOMAIN = 1
ROBOT_DOMAIN = 0
DISCOVERY_PORT_BASE = 7400


class DdsError(UserError):
    """DDS could not start on the requested interface or domain."""


@dataclass(frozen=True)
class DdsConfig:
    """Where the low-level topics live."""

    interface: str = "lo"
    domain: int = DEFAULT_SIM_DOMAIN

    @property
    def loopback(self) -> bool:
        return self.interface in ("lo", "lo0")

    def xml(self) -> str:
        """The Cyclone configuration of this interface (the same for every peer on it)."""
        multicast = "false" if self.loopback else "default"
        peers = "<Peers><Peer address=\"127.0.0.1\"/></Peers>" if self.loopback else ""
        return (
            "<CycloneDDS><Domain Id=\"any\"><General><Interfaces>"
            f"<NetworkInterface name=\"{self.interface}\" multicast=\"{multicast}\"/>"
            "</Interfaces></General>"
            f"<Discovery>{peers}<ParticipantIndex>auto</ParticipantIndex>"
            "<MaxAutoParticipantIndex>32</MaxAutoParticipantIndex></Discovery>"
            "</Domain></CycloneDDS>"
        )

    @staticmethod
    def parse(spec: str, domain: int | None = None) -> DdsConfig:
        """`dds` or `dds:IFACE` (the `--robot` option's form) -> a config."""
        _, _, iface = spec.partition(":")
        iface = iface or "lo"
        if domain is None:
            domain = DEFAULT_SIM_DOMAIN if iface in ("lo", "lo0") else ROBOT_DOMAIN
        return DdsConfig(iface, domain)


def _check_interface(name: str) -> None:
    if not os.path.exists(f"/sys/class/net/{name}") and name not in ("lo", "lo0"):
        known = ", ".join(sorted(os.listdir("/sys/class/net"))) if os.path.isdir("/sys/class/net") else "?"
        raise DdsError(f"network interface {name!r} not found (this computer has: {known})")


class RawWriter:
    """Writes ready sample bytes on a topic."""

    def __init__(self, writer):
        from cyclonedds._clayer import ddspy_write

        self._writer = writer
        self._write = ddspy_write

    def write(self, data: bytes) -> None:
        ret = self._write(self._writer._ref, data)
        if ret < 0:
            raise DdsError(f"DDS write failed with code {ret}")


class RawReader:
    """Takes raw samples of a topic, waiting on a WaitSet."""

    def __init__(self, participant, reader):
        from cyclonedds._clayer import ddspy_take
        from cyclonedds.core import InstanceState, ReadCondition, SampleState, ViewState, WaitSet

        self._reader = reader
        self._take = ddspy_take
        mask = SampleState.NotRead | ViewState.Any | InstanceState.Any
        self._mask = mask
        self._condition = ReadCondition(reader, mask)
        self._waitset = WaitSet(participant)
        self._waitset.attach(self._condition)

    def wait(self, timeout_s: float) -> bool:
        """Block until a sample is there or `timeout_s` passes; True when one is."""
        return self._waitset.wait(int(timeout_s * 1e9)) > 0

    def take(self, n: int = 16) -> list[bytes]:
        """Up to `n` samples waiting, oldest first (valid data only)."""
        ret = self._take(self._reader._ref, self._mask, n)
        if isinstance(ret, int):
            raise DdsError(f"DDS take failed with code {ret}")
        return [data for data, info in ret if info.valid_data]


READER_DEPTH = 4
_DOMAINS: dict[int, tuple[str, object]] = {}  # Cyclone configures a domain once per process


_DOMAINS_LOCK = threading.Lock()


def _domain(domain_type, config: DdsConfig):
    """The process's Domain of `config.domain`, opened with this interface's XML once."""
    xml = config.xml()
    with _DOMAINS_LOCK:
        if config.domain not in _DOMAINS:
            _DOMAINS[config.domain] = (xml, domain_type(config.domain, xml))
        known, domain = _DOMAINS[config.domain]
    if known != xml:
        raise DdsError(f"DDS domain {config.domain} is already open on another interface "
                       "in this process")  # fmt: skip
    return domain


class Channel:
    """One participant with the G1's `rt/lowstate` and `rt/lowcmd` topics."""

    def __init__(self, config: DdsConfig):
        _check_interface(config.interface)
        try:
            from cyclonedds.domain import Domain, DomainParticipant
            from cyclonedds.pub import DataWriter
            from cyclonedds.qos import Policy, Qos
            from cyclonedds.sub import DataReader
            from cyclonedds.topic import Topic
        except ImportError as exc:
            raise DdsError(f"cyclonedds is not installed ({exc}); pip install cyclonedds==11.0.1") from None
        from control.unitree.messages import LOWCMD_TOPIC, LOWSTATE_TOPIC, LowCmd_, LowState_

        self.config = config
        try:
            self._domain = _domain(Domain, config)
            self.participant = DomainParticipant(config.domain)
        except Exception as exc:  # cyclonedds raises DDSException with the C error
            raise DdsError(f"cannot start DDS on {config.interface} domain {config.domain}: {exc}") from None
        self._topics = {
            LOWSTATE_TOPIC: Topic(self.participant, LOWSTATE_TOPIC, LowState_),
            LOWCMD_TOPIC: Topic(self.participant, LOWCMD_TOPIC, LowCmd_),
        }
        # A few samples deep: a burst (a late publisher catching up) reaches the reader whole,
        # and every LowState gets its LowCmd; readers act on the newest.
        self._reader_qos = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(READER_DEPTH))
        self._writer_qos = Qos(Policy.Reliability.Reliable(0), Policy.History.KeepLast(1))
        self._DataReader, self._DataWriter = DataReader, DataWriter

    def writer(self, topic: str) -> RawWriter:
        return RawWriter(self._DataWriter(self.participant, self._topics[topic], qos=self._writer_qos))

    def reader(self, topic: str) -> RawReader:
        return RawReader(self.participant, self._DataReader(self.participant, self._topics[topic],
                                                            qos=self._reader_qos))  # fmt: skip
