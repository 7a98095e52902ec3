"""The mapping file: how topics (or table columns) become canonical streams.

A mapping is a TOML file::

    time = "header"          # default time source: "header" stamp where present, or "log" time
    clock_offset_s = 0.0     # added to every timestamp of the log

    [[stream]]
    topic = "/ft_sensor/wrench"   # a topic of a bag or MCAP file ...
    name = "human/wrench"         # ... becomes this canonical stream
    field = "wrench"              # optional: the sub-message to read (a dotted path)
    frame = "ft_link"             # optional: overrides the frame the message states
    scale = 1.0                   # optional: multiplies every value (0.001 for mm -> m)
    clock_offset_s = 0.0          # optional: added to this stream's timestamps
    time = "log"                  # optional: overrides the log-wide time source

    [[stream]]                    # for CSV / Parquet: columns instead of a topic
    columns = ["Fx", "Fy", "Fz", "Tx", "Ty", "Tz"]
    name = "human/wrench"
    units = ["N", "N", "N", "N·m", "N·m", "N·m"]   # optional

    [table]                       # CSV / Parquet only
    time_column = "time"          # optional: the column holding time ...
    time_unit = "s"               # ... in s, ms, us or ns
    rate_hz = 1000.0              # or: no time column, samples at this rate from t = 0

Unknown keys are errors, so that a typo is not silently ignored.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .errors import LogReadError

TIME_SOURCES = ("header", "log")
TIME_UNITS = {"s": 1_000_000_000, "ms": 1_000_000, "us": 1_000, "ns": 1}


@dataclass(frozen=True)
class StreamRule:
    """One ``[[stream]]`` entry: a topic or a set of table columns -> one canonical stream."""

    name: str
    topic: str | None = None
    columns: tuple[str, ...] = ()
    field: str = ""
    frame: str | None = None
    units: tuple[str, ...] = ()
    scale: float = 1.0
    clock_offset_s: float = 0.0
    time: str | None = None


@dataclass(frozen=True)
class TableOptions:
    time_column: str | None = None
    time_unit: str = "s"
    rate_hz: float | None = None


@dataclass(frozen=True)
class MappingSpec:
    time: str = "header"
    clock_offset_s: float = 0.0
    streams: tuple[StreamRule, ...] = ()
    table: TableOptions = field(default_factory=TableOptions)
    source: str = ""  # the file it came from, for provenance

    def rule_for_topic(self, topic: str) -> StreamRule | None:
        for rule in self.streams:
            if rule.topic == topic:
                return rule
        return None

    def offset_ns(self, rule: StreamRule | None) -> int:
        extra = rule.clock_offset_s if rule else 0.0
        return int(round((self.clock_offset_s + extra) * 1e9))

    def time_source(self, rule: StreamRule | None) -> str:
        return (rule.time if rule and rule.time else None) or self.time


def _take(d: dict[str, Any], allowed: set[str], where: str, path: str) -> None:
    unknown = sorted(set(d) - allowed)
    if unknown:
        raise LogReadError(path, where, f"unknown key {unknown[0]!r} (allowed: {', '.join(sorted(allowed))})")


def load_mapping(path: str | Path) -> MappingSpec:
    """Read and check a mapping TOML file; errors name the file and the entry."""
    p = Path(path)
    if not p.is_file():
        raise LogReadError(p, "", "mapping file not found")
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise LogReadError(p, "", f"not valid TOML: {exc}") from None
    return mapping_from_dict(data, str(p))


def mapping_from_dict(data: dict[str, Any], path: str = "<mapping>") -> MappingSpec:
    _take(data, {"time", "clock_offset_s", "stream", "table"}, "top level", path)
    time = data.get("time", "header")
    if time not in TIME_SOURCES:
        raise LogReadError(path, "time", f"must be one of {TIME_SOURCES}, not {time!r}")
    rules = []
    for i, entry in enumerate(data.get("stream", [])):
        where = f"[[stream]] entry {i + 1}"
        _take(
            entry,
            {"name", "topic", "columns", "field", "frame", "units", "scale", "clock_offset_s", "time"},
            where,
            path,
        )
        if "name" not in entry:
            raise LogReadError(path, where, "has no 'name'")
        if ("topic" in entry) == ("columns" in entry):
            raise LogReadError(path, where, "needs exactly one of 'topic' or 'columns'")
        if entry.get("time") not in (None, *TIME_SOURCES):
            raise LogReadError(path, where, f"time must be one of {TIME_SOURCES}")
        rules.append(
            StreamRule(
                name=str(entry["name"]),
                topic=entry.get("topic"),
                columns=tuple(entry.get("columns", ())),
                field=str(entry.get("field", "")),
                frame=entry.get("frame"),
                units=tuple(entry.get("units", ())),
                scale=float(entry.get("scale", 1.0)),
                clock_offset_s=float(entry.get("clock_offset_s", 0.0)),
                time=entry.get("time"),
            )
        )
    table = data.get("table", {})
    _take(table, {"time_column", "time_unit", "rate_hz"}, "[table]", path)
    unit = table.get("time_unit", "s")
    if unit not in TIME_UNITS:
        raise LogReadError(path, "[table] time_unit", f"must be one of {sorted(TIME_UNITS)}, not {unit!r}")
    return MappingSpec(
        time=time,
        clock_offset_s=float(data.get("clock_offset_s", 0.0)),
        streams=tuple(rules),
        table=TableOptions(table.get("time_column"), unit, table.get("rate_hz")),
        source=path,
    )
