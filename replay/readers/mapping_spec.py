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
    time_unit = "s"               # ... in s, ms, us or ns (default: the header's unit, else s)
    rate_hz = 1000.0              # or: no time column, samples at this rate from t = 0
    skip_rows = 1                 # CSV: lines above the header (a title); default: recognised
    delimiter = ";"               # CSV: one character, or "\t"; default: sniffed
    decimal = ","                 # CSV: "." or ","; default: sniffed
    comment = "#"                 # CSV: lines starting with it are skipped; default: none

Unknown keys are errors, so that a typo is not silently ignored.
"""

from __future__ import annotations

import difflib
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
    """``[table]``: how a CSV / Parquet table is laid out. ``None`` means "not set": the
    reader then sniffs it (delimiter, decimal mark, title lines) or takes the header's unit."""

    time_column: str | None = None
    time_unit: str | None = None
    rate_hz: float | None = None
    skip_rows: int | None = None
    delimiter: str | None = None
    decimal: str | None = None
    comment: str | None = None


TABLE_KEYS = ("comment", "decimal", "delimiter", "rate_hz", "skip_rows", "time_column", "time_unit")


def _table_options(table: Any, path: str) -> TableOptions:
    """The ``[table]`` section, checked key by key: each error names the key."""
    if not isinstance(table, dict):
        raise LogReadError(path, "[table]", f"must be a table of keys, not {type(table).__name__}")
    for key in table:
        if key not in TABLE_KEYS:
            close = difflib.get_close_matches(str(key), TABLE_KEYS, n=1)
            hint = f"did you mean {close[0]!r}? " if close else ""
            raise LogReadError(
                path, "[table]", f"unknown key {key!r} ({hint}allowed: {', '.join(TABLE_KEYS)})"
            )

    def text(key: str) -> str | None:
        value = table.get(key)
        if value is not None and not isinstance(value, str):
            raise LogReadError(path, f"[table] {key}", f"must be a string, not {value!r}")
        return value

    def char(key: str, allowed: str | None = None) -> str | None:
        value = text(key)
        if value is None:
            return None
        if len(value) != 1 or value in '\r\n"':
            problem = f'must be one character (a tab is "\\t"), not {value!r}'
            raise LogReadError(path, f"[table] {key}", problem)
        if allowed is not None and value not in allowed:
            raise LogReadError(path, f"[table] {key}", f"must be one of {list(allowed)}, not {value!r}")
        return value

    unit = text("time_unit")
    if unit is not None and unit not in TIME_UNITS:
        raise LogReadError(path, "[table] time_unit", f"must be one of {sorted(TIME_UNITS)}, not {unit!r}")
    rate = table.get("rate_hz")
    if rate is not None and (isinstance(rate, bool) or not isinstance(rate, (int, float)) or not rate > 0):
        raise LogReadError(path, "[table] rate_hz", f"must be a positive number, not {rate!r}")
    skip = table.get("skip_rows")
    if skip is not None and (isinstance(skip, bool) or not isinstance(skip, int) or skip < 0):
        raise LogReadError(path, "[table] skip_rows", f"must be a whole number >= 0, not {skip!r}")
    delimiter, decimal = char("delimiter"), char("decimal", ".,")
    comment = char("comment")
    if delimiter is not None and delimiter == (decimal or "."):
        problem = f"{delimiter!r} is also the decimal mark; set [table] decimal or another delimiter"
        raise LogReadError(path, "[table] delimiter", problem)
    if comment is not None and comment in (delimiter, decimal):
        raise LogReadError(path, "[table] comment", f"{comment!r} is also the delimiter or the decimal mark")
    return TableOptions(
        text("time_column"),
        unit,
        float(rate) if rate is not None else None,
        skip,
        delimiter,
        decimal,
        comment,
    )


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
        data = tomllib.loads(p.read_bytes().decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise LogReadError(p, f"byte {exc.start}", "not UTF-8 text, so not a TOML file") from None
    except tomllib.TOMLDecodeError as exc:
        raise LogReadError(p, "", f"not valid TOML: {exc}") from None
    except (OSError, RecursionError) as exc:
        raise LogReadError(p, "", f"cannot be read as TOML: {type(exc).__name__}") from None
    try:
        return mapping_from_dict(data, str(p))
    except (TypeError, ValueError, AttributeError, OverflowError) as exc:
        # a value of the wrong kind (a table where a list belongs, text where a number does)
        raise LogReadError(p, "", f"a value has the wrong type: {exc}") from None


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
    table = _table_options(data.get("table", {}), path)
    return MappingSpec(
        time=time,
        clock_offset_s=float(data.get("clock_offset_s", 0.0)),
        streams=tuple(rules),
        table=table,
        source=path,
    )
