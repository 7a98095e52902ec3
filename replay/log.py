"""The canonical log: timestamped streams, events, label segments and metadata.

Everything downstream of the readers speaks only these types. They are immutable
values: arrays are made read-only on construction, and "changing" a log means
building a new one (``Log.replace``).

Time is log time in int64 nanoseconds. Values are float64, one row per sample and
one named column per quantity, in SI units (N, N·m, m, s, rad, m/s, rad/s).
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: The epoch of synthesised logs (2026-01-01T00:00:00Z, in ns): their stamps look like recorded
#: ones, and every scenario's trials share it.
EPOCH_NS = 1_767_225_600_000_000_000

#: Columns of the canonical stream kinds (see docs/architecture.md).
WRENCH_COLUMNS = ("fx", "fy", "fz", "tx", "ty", "tz")
WRENCH_UNITS = ("N", "N", "N", "N·m", "N·m", "N·m")
POSE_COLUMNS = ("x", "y", "z", "qx", "qy", "qz", "qw")
POSE_UNITS = ("m", "m", "m", "1", "1", "1", "1")
TWIST_COLUMNS = ("vx", "vy", "vz", "wx", "wy", "wz")
TWIST_UNITS = ("m/s", "m/s", "m/s", "rad/s", "rad/s", "rad/s")

#: Canonical stream names the studies record, with the kind of columns each holds.
#: Several objects are one stream per object, ``objects/<object_id>/pose``.
CANONICAL_STREAMS = {
    "human/wrench": "wrench",
    "robot/wrench": "wrench",
    "hand/pose": "pose",
    "robot/ee_pose": "pose",
    "object/pose": "pose",
    "robot/joints": "joints",
    "robot/cmd_twist": "twist",
}


def object_pose_stream(object_id: str) -> str:
    """Name of the pose stream of one object among several (``objects/<id>/pose``)."""
    return f"objects/{object_id}/pose"


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Stream:
    """One timestamped signal.

    ``t_ns`` is (N,) int64 log time in nanoseconds; ``values`` is (N, C) float64 with one
    column per entry of ``columns``; ``units`` gives each column's SI unit; ``frame``
    names the coordinate frame the values are expressed in ("" when not spatial).
    """

    name: str
    t_ns: np.ndarray
    values: np.ndarray
    columns: tuple[str, ...]
    units: tuple[str, ...] = ()
    frame: str = ""

    def __post_init__(self) -> None:
        t = np.ascontiguousarray(self.t_ns, dtype=np.int64).reshape(-1)
        v = np.ascontiguousarray(self.values, dtype=np.float64)
        if v.ndim == 1:
            v = v.reshape(-1, 1)
        if v.ndim != 2 or v.shape[0] != t.shape[0]:
            raise ValueError(
                f"stream {self.name!r}: values of shape {v.shape} do not match {t.shape[0]} timestamps"
            )
        columns = tuple(self.columns)
        if len(columns) != v.shape[1]:
            raise ValueError(f"stream {self.name!r}: {len(columns)} column names for {v.shape[1]} columns")
        units = tuple(self.units) if self.units else ("",) * len(columns)
        if len(units) != len(columns):
            raise ValueError(f"stream {self.name!r}: {len(units)} units for {len(columns)} columns")
        object.__setattr__(self, "t_ns", _frozen(t))
        object.__setattr__(self, "values", _frozen(v))
        object.__setattr__(self, "columns", columns)
        object.__setattr__(self, "units", units)

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Stream):
            return NotImplemented
        return (
            self.name == other.name
            and self.columns == other.columns
            and self.units == other.units
            and self.frame == other.frame
            and np.array_equal(self.t_ns, other.t_ns)
            # equal_nan: a NaN written and read back is the same sample
            and np.array_equal(self.values, other.values, equal_nan=True)
        )

    __hash__ = None  # type: ignore[assignment]

    def column(self, name: str) -> np.ndarray:
        """The (N,) values of one column."""
        return self.values[:, self.columns.index(name)]

    def between(self, start_ns: int, end_ns: int) -> Stream:
        """Samples with ``start_ns <= t < end_ns`` (the stream must be time-ordered)."""
        i0, i1 = np.searchsorted(self.t_ns, [start_ns, end_ns], side="left")
        return dataclasses.replace(self, t_ns=self.t_ns[i0:i1], values=self.values[i0:i1])

    def rate_hz(self) -> float:
        """Median sample rate in Hz (0.0 for fewer than two samples)."""
        if len(self) < 2:
            return 0.0
        dt = np.diff(self.t_ns)
        dt = dt[dt > 0]
        return float(1e9 / np.median(dt)) if dt.size else 0.0


@dataclass(frozen=True)
class Event:
    """Something that happened at one instant: a trial's true target, a text message, a mode switch."""

    t_ns: int
    kind: str
    data: Mapping[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {"t_ns": int(self.t_ns), "kind": self.kind, "data": dict(self.data)}

    @staticmethod
    def from_json(d: Mapping[str, Any]) -> Event:
        return Event(int(d["t_ns"]), str(d["kind"]), dict(d.get("data", {})))


def shown(value: Any, width: int = 40) -> str:
    """A value for an error message: its repr when short and plain ASCII, else only its type, so
    that no damaged file's bytes are ever echoed."""
    text = repr(value)
    if len(text) <= width and text.isascii() and text.isprintable() and "\\x" not in text:
        return text
    return f"a {type(value).__name__}"


@dataclass(frozen=True)
class Segment:
    """A labelled interval ``[start_ns, end_ns)`` of a log."""

    start_ns: int
    end_ns: int
    label: str
    annotator: str = ""
    confidence: float | None = None
    note: str = ""

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @staticmethod
    def from_json(d: Mapping[str, Any]) -> Segment:
        """A segment from its JSON form; anything else is a ``ValueError`` saying which field."""
        if not isinstance(d, Mapping):
            raise ValueError(f"a label segment is a JSON object, not {type(d).__name__}")
        try:
            start, end = d["start_ns"], d["end_ns"]
            label = d["label"]
        except KeyError as exc:
            raise ValueError(f"a label segment needs {exc.args[0]!r}") from None
        for key, value in (("start_ns", start), ("end_ns", end)):
            if isinstance(value, bool) or not isinstance(value, int | float) or value != value:
                raise ValueError(f"a label segment's {key} is a number of ns, not {shown(value)}")
            if isinstance(value, float) and not abs(value) < 2**63:
                raise ValueError(f"a label segment's {key} is out of range: {shown(value)}")
        confidence = d.get("confidence")
        if confidence is not None and (
            isinstance(confidence, bool) or not isinstance(confidence, int | float)
        ):
            raise ValueError(f"a label segment's confidence is a number, not {shown(confidence)}")
        return Segment(
            int(start),
            int(end),
            str(label),
            str(d.get("annotator", "")),
            None if confidence is None else float(confidence),
            str(d.get("note", "")),
        )


#: Metadata keys every log may carry (others are allowed too).
METADATA_KEYS = ("log_id", "scenario", "participant", "trial", "condition", "source", "mapping")


@dataclass(frozen=True, eq=False)
class Log:
    """A whole recording: streams by name, events, label segments and metadata."""

    streams: Mapping[str, Stream]
    events: tuple[Event, ...] = ()
    segments: tuple[Segment, ...] = ()
    metadata: Mapping[str, Any] = field(default_factory=dict)
    #: what the reader noticed (irregular stamps, salvaged damage); not part of equality,
    #: since it says how a file was read, not what the log holds
    warnings: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        streams = dict(self.streams)
        for name, s in streams.items():
            if s.name != name:
                raise ValueError(f"stream registered as {name!r} is named {s.name!r}")
        object.__setattr__(self, "streams", dict(sorted(streams.items())))
        object.__setattr__(self, "events", tuple(sorted(self.events, key=lambda e: (e.t_ns, e.kind))))
        object.__setattr__(self, "segments", tuple(self.segments))
        object.__setattr__(self, "warnings", tuple(self.warnings))
        # JSON round trip: metadata must be plain data so that every format can store it
        object.__setattr__(self, "metadata", json.loads(json.dumps(dict(self.metadata), sort_keys=True)))

    @staticmethod
    def from_streams(
        streams: Iterable[Stream],
        events: Iterable[Event] = (),
        segments: Iterable[Segment] = (),
        metadata: Mapping[str, Any] | None = None,
        warnings: Iterable[str] = (),
    ) -> Log:
        return Log(
            {s.name: s for s in streams},
            tuple(events),
            tuple(segments),
            dict(metadata or {}),
            tuple(warnings),
        )

    def __getitem__(self, name: str) -> Stream:
        return self.streams[name]

    def __contains__(self, name: object) -> bool:
        return name in self.streams

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Log):
            return NotImplemented
        return (
            list(self.streams) == list(other.streams)
            and all(self.streams[k] == other.streams[k] for k in self.streams)
            and self.events == other.events
            and self.segments == other.segments
            and self.metadata == other.metadata
        )

    __hash__ = None  # type: ignore[assignment]

    def replace(self, **changes: Any) -> Log:
        return dataclasses.replace(self, **changes)

    @property
    def start_ns(self) -> int | None:
        starts = [int(s.t_ns.min()) for s in self.streams.values() if len(s)]
        starts += [e.t_ns for e in self.events]
        return min(starts) if starts else None

    @property
    def end_ns(self) -> int | None:
        ends = [int(s.t_ns.max()) for s in self.streams.values() if len(s)]
        ends += [e.t_ns for e in self.events]
        return max(ends) if ends else None

    def between(self, start_ns: int, end_ns: int) -> Log:
        """The part of the log with ``start_ns <= t < end_ns``; segments are clipped to it."""
        segs = [
            dataclasses.replace(s, start_ns=max(s.start_ns, start_ns), end_ns=min(s.end_ns, end_ns))
            for s in self.segments
            if s.end_ns > start_ns and s.start_ns < end_ns
        ]
        return Log(
            {k: s.between(start_ns, end_ns) for k, s in self.streams.items()},
            tuple(e for e in self.events if start_ns <= e.t_ns < end_ns),
            tuple(segs),
            self.metadata,
            self.warnings,
        )


def concat_streams(parts: Sequence[Stream]) -> Stream:
    """Join pieces of one stream (same name, columns, units, frame) in the given order."""
    first = parts[0]
    for p in parts[1:]:
        if (p.name, p.columns, p.units, p.frame) != (first.name, first.columns, first.units, first.frame):
            raise ValueError(f"stream {first.name!r}: pieces disagree on columns, units or frame")
    return dataclasses.replace(
        first,
        t_ns=np.concatenate([p.t_ns for p in parts]),
        values=np.concatenate([p.values for p in parts]),
    )
