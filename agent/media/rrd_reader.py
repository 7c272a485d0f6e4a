"""Read back a g1talk `.rrd` recording (as agent.media.rrd_writer writes it) into memory.

`read_recording` gives the entities, time span, scalar series, texts, transforms and audio of a
recording, optionally of the entities under one prefix only. Used by the tests (to check what
was written), by `g1talk render` (to turn a recording into a video) and by anyone reviewing a
recording without the viewer. An unreadable or missing file raises RecordingError.
"""

from __future__ import annotations

import warnings
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from control.errors import UserError

TIMELINE = "time"


class RecordingError(UserError):
    """A recording that cannot be read."""


@dataclass
class EntityData:
    """Everything logged on one entity path, on the 'time' timeline (static rows at t = nan)."""

    times: list[float] = field(default_factory=list)
    columns: dict[str, list] = field(default_factory=lambda: defaultdict(list))
    static: dict[str, object] = field(default_factory=dict)


@dataclass
class RecordingContents:
    path: Path
    entities: dict[str, EntityData]

    @property
    def entity_paths(self) -> list[str]:
        return sorted(self.entities)

    def time_span(self) -> tuple[float, float]:
        """(first, last) time in seconds over all temporal data."""
        ts = [t for e in self.entities.values() for t in e.times]
        if not ts:
            return (0.0, 0.0)
        return (min(ts), max(ts))

    def scalars(self, entity: str) -> tuple[np.ndarray, np.ndarray]:
        """(times, values) of a Scalars entity, sorted by time."""
        e = self._get(entity)
        vals = e.columns.get("Scalars:scalars", [])
        times = [t for t, v in zip(e.times, vals) if v is not None]
        values = [v[0] for v in vals if v is not None]
        order = np.argsort(times)
        return np.asarray(times)[order], np.asarray(values, dtype=float)[order]

    def texts(self, entity_prefix: str) -> list[tuple[float, str, str]]:
        """(time, entity, text) of every TextLog under a prefix, sorted by time."""
        out = []
        for path, e in self.entities.items():
            if not path.startswith(entity_prefix):
                continue
            for t, text in zip(e.times, e.columns.get("TextLog:text", [])):
                if text is not None:
                    out.append((t, path, text[0]))
        return sorted(out)

    def transforms(self, entity: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(times, translations (T,3), quaternions xyzw (T,4)) of a per-frame Transform3D."""
        e = self._get(entity)
        rows = [
            (t, tr[0], q[0])
            for t, tr, q in zip(
                e.times, e.columns["Transform3D:translation"], e.columns["Transform3D:quaternion"]
            )
            if tr is not None and q is not None
        ]
        rows.sort(key=lambda r: r[0])
        return (np.array([r[0] for r in rows]), np.array([r[1] for r in rows]),
                np.array([r[2] for r in rows]))  # fmt: skip

    def audio(self, entity_prefix: str = "audio") -> list[tuple[float, bytes]]:
        """(start time, WAV bytes) of every AssetAudio under a prefix."""
        out = []
        for path, e in self.entities.items():
            if path.startswith(entity_prefix):
                for t, blob in zip(e.times, e.columns.get("AssetAudio:blob", [])):
                    if blob is not None:
                        out.append((t, bytes(blob[0])))
        return sorted(out, key=lambda x: x[0])

    def _get(self, entity: str) -> EntityData:
        key = entity if entity.startswith("/") else "/" + entity
        if key not in self.entities:
            raise RecordingError(f"{self.path} has no entity {entity}")
        return self.entities[key]


def read_recording(path: str | Path, entity_filter: str | None = None) -> RecordingContents:
    """Load a recording's data (optionally only entities under a prefix) into memory."""
    import pyarrow as pa
    from rerun.chunk import RrdReader

    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"recording not found: {path}")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "no footer": handled below
            reader = RrdReader(str(path))
        try:
            chunks = list(reader.store().stream())
        except RuntimeError as exc:
            if "footer" not in str(exc):
                raise
            # No footer: a copy taken while the recording was still being written (chat's /save).
            # Rerun reads such files; so do we, by scanning the whole file.
            chunks = list(reader.stream().to_chunks())
    except Exception as exc:
        raise RecordingError(f"{path} is not a readable rerun recording ({exc})") from None
    entities: dict[str, EntityData] = defaultdict(EntityData)
    prefix = None if entity_filter is None else "/" + entity_filter.lstrip("/")
    for chunk in chunks:
        ep = chunk.entity_path
        if prefix is not None and not ep.startswith(prefix):
            continue
        batch = chunk.to_record_batch()
        names = [n for n in batch.schema.names if ":" in n]
        e = entities[ep]
        if chunk.is_static:
            for n in names:
                e.static[n] = batch.column(n).to_pylist()
            continue
        if TIMELINE not in batch.schema.names:
            continue
        t = batch.column(TIMELINE).cast(pa.int64()).to_numpy(zero_copy_only=False) * 1e-9
        start = len(e.times)
        e.times.extend(t.tolist())
        for n in names:
            col = e.columns[n]
            col.extend([None] * (start - len(col)))
            col.extend(batch.column(n).to_pylist())
        for n in list(e.columns):
            e.columns[n].extend([None] * (len(e.times) - len(e.columns[n])))
    return RecordingContents(path=path, entities=dict(entities))
