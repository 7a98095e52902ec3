"""Reading and writing logs: ``open_log`` detects the format from the file's bytes.

MCAP files, ROS1 bags, ROS2 bag directories (sqlite3 or MCAP storage) and CSV / Parquet
tables all become the same canonical ``Log``. See ``mapping_spec`` for the mapping file.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..log import Log
from .assemble import Assembler, topic_table
from .errors import Damaged, LogReadError
from .mapping_spec import MappingSpec, load_mapping
from .raw import RawLog

__all__ = [
    "LogReadError",
    "MappingSpec",
    "detect_format",
    "inspect_log",
    "iter_windows",
    "load_mapping",
    "open_log",
    "open_raw",
]

_SQLITE = b"SQLite format 3\x00"
_MCAP = b"\x89MCAP"
_ROS1 = b"#ROSBAG V2.0"
_PARQUET = b"PAR1"
#: what a file's name promises, and what its first bytes must then be
_BY_NAME = {
    ".bag": ("ros1", "not a ROS1 bag: it does not start with #ROSBAG V2.0"),
    ".mcap": ("mcap", "not an MCAP file: it does not start with the MCAP magic bytes (0x89 MCAP)"),
    ".db3": ("ros2", "not an sqlite3 database: it does not start with 'SQLite format 3'"),
    ".parquet": ("parquet", "not a Parquet file: it does not start with PAR1"),
    ".pq": ("parquet", "not a Parquet file: it does not start with PAR1"),
}
_SNIFF = 65536  # bytes read to tell text from binary
#: bytes that do not occur in a text table: C0 controls other than tab, line feed, vertical
#: tab, form feed, carriage return, and DEL
_CONTROL = bytes([*range(0, 9), *range(14, 32), 127])


def _binary_byte(sample: bytes) -> int | None:
    """The offset of the first byte that marks ``sample`` as binary, or None for text.

    A NUL anywhere is binary; other control bytes are binary when more than one in a thousand
    are (one flipped bit in a text table leaves it a damaged table, which the CSV reader places
    at its row)."""
    bad = len(sample) - len(sample.translate(None, _CONTROL))
    if bad and (b"\x00" in sample or bad > len(sample) // 1000):
        return min(i for i in (sample.find(bytes([c])) for c in _CONTROL) if i >= 0)
    return None


def detect_format(path: str | Path) -> str:
    """``mcap``, ``ros1``, ``ros2`` (a bag directory), ``parquet`` or ``csv``, from the content.

    The first bytes decide: a file that starts with a format's magic bytes is that format,
    whatever its name. A file that starts with none of them is refused with the error of the
    format its name promises (``.bag``, ``.mcap``, ``.db3``, ``.parquet``), and a binary one
    with no such name is refused as no known format: only text is ever read as CSV.
    """
    p = Path(path)
    if not p.exists():
        raise LogReadError(p, "", "no such file or directory")
    if p.is_dir():
        return "ros2"
    if p.name == "metadata.yaml":
        return "ros2"
    try:
        with open(p, "rb") as f:
            sample = f.read(_SNIFF)
    except OSError as exc:
        raise LogReadError(p, "", exc.strerror or str(exc)) from None
    head = sample[:16]
    if not head:
        raise LogReadError(p, "byte 0", "the file is empty")
    if head.startswith(_MCAP):
        return "mcap"
    if head.startswith(_ROS1):
        return "ros1"
    if head.startswith(b"#ROSBAG V"):
        version = head[9:12]
        shown = f" {version.decode()}" if version.replace(b".", b"").isdigit() else ""
        raise LogReadError(p, "byte 0", f"ROS1 bag version{shown} is not supported (2.0 is)")
    if head.startswith(_PARQUET):
        return "parquet"
    if head.startswith(_SQLITE):
        if (p.parent / "metadata.yaml").is_file():
            return "ros2"
        raise LogReadError(p, "", "an sqlite3 file without the metadata.yaml of a ROS2 bag beside it")
    promised = _BY_NAME.get(p.suffix.lower())
    if promised is not None:
        raise LogReadError(p, "byte 0", promised[1])
    at = _binary_byte(sample)
    if at is not None:
        raise LogReadError(
            p,
            f"byte {at}",
            "a binary file, not a text table, and not a log format hrc-replay knows "
            "(MCAP, ROS1/ROS2 bag, CSV, Parquet)",
        )
    return "csv"


def open_raw(path: str | Path, salvage: bool = False, time_range: tuple[int, int] | None = None) -> RawLog:
    """The container level of a binary log (MCAP or bag): connections and raw batches."""
    fmt = detect_format(path)
    if fmt == "mcap":
        from .mcap import read_mcap

        return read_mcap(path, salvage=salvage, time_range=time_range)
    if fmt == "ros1":
        from .rosbag1 import read_ros1

        return read_ros1(path, salvage=salvage)
    if fmt == "ros2":
        from .rosbag2 import read_rosbag2

        p = Path(path)
        return read_rosbag2(p if p.is_dir() else p.parent, salvage=salvage)
    raise LogReadError(path, "", f"a {fmt} table has no message container")


def _mapping(mapping: MappingSpec | str | Path | None) -> MappingSpec | None:
    if mapping is None or isinstance(mapping, MappingSpec):
        return mapping
    return load_mapping(mapping)


def open_log(
    path: str | Path,
    mapping: MappingSpec | str | Path | None = None,
    salvage: bool = False,
    rate_hz: float | None = None,
) -> Log:
    """Read a whole log into canonical streams.

    ``mapping`` is a ``MappingSpec`` or the path of a mapping TOML file. ``salvage`` keeps
    everything before any damage and lists what was dropped in ``Log.warnings``;
    without it damage raises ``LogReadError``. ``rate_hz`` is for tables without a time column.
    """
    return _read(path, _mapping(mapping), salvage, rate_hz)[0]


def _read(path, spec, salvage, rate_hz, time_range=None) -> tuple[Log, Assembler | None, str]:
    fmt = detect_format(path)
    if fmt in ("csv", "parquet"):
        from .tabular import read_table

        return read_table(path, mapping=spec, rate_hz=rate_hz, salvage=salvage), None, fmt
    raw = open_raw(path, salvage=salvage, time_range=time_range)
    asm = Assembler(raw, spec, salvage=salvage)
    try:
        for batch in raw.batches:
            asm.add(batch)
    except Damaged as exc:  # a payload that does not decode as its type
        if not salvage:
            raise LogReadError(path, exc.place, exc.problem) from None
        raw.warnings.append(f"{exc.place}: {exc.problem}; dropped from there on")
    return asm.finish(), asm, raw.format


@dataclass(frozen=True)
class Window:
    """One piece of a long log: ``[start_ns, end_ns)`` and the samples inside it."""

    start_ns: int
    end_ns: int
    log: Log


def iter_windows(
    path: str | Path, window_s: float, mapping: MappingSpec | str | Path | None = None
) -> Iterator[Window]:
    """Read a long log piece by piece, each ``window_s`` seconds of log time.

    For MCAP only the chunks that overlap a window are decoded, so memory stays bounded by
    the window, not the log. Other formats are read whole, then cut.
    """
    spec = _mapping(mapping)
    step = int(round(window_s * 1e9))
    if step <= 0:
        raise ValueError("window_s must be positive")
    span = _mcap_span(Path(path)) if detect_format(path) == "mcap" else None
    if span is None:  # no chunk index to choose chunks by: read whole, then cut
        log = open_log(path, spec)
        if log.start_ns is None:
            return
        for t0 in range(log.start_ns, log.end_ns + 1, step):
            yield Window(t0, t0 + step, log.between(t0, t0 + step))
        return
    # chunks are chosen by their log-time range; samples are then cut by their own stamps
    for t0 in range(span[0], span[1] + 1, step):
        log, _, _ = _read(path, spec, False, None, time_range=(t0, t0 + step))
        yield Window(t0, t0 + step, log.between(t0, t0 + step))


def _mcap_span(path: Path) -> tuple[int, int] | None:
    """First and last log time of an MCAP file's chunks, from its chunk index."""
    from .mcap import _McapFile

    mf = _McapFile(path, False, None)
    mf.read_summary()
    if not mf.chunk_ranges:
        return None
    return min(r[0] for r in mf.chunk_ranges), max(r[1] for r in mf.chunk_ranges)


def inspect_log(
    path: str | Path, mapping: MappingSpec | str | Path | None = None, salvage: bool = False
) -> dict[str, Any]:
    """What ``replay inspect`` prints: format, time span, topics and the streams they became."""
    log, asm, fmt = _read(path, _mapping(mapping), salvage, None)
    start, end = log.start_ns, log.end_ns
    topics = topic_table(asm) if asm is not None else []
    return {
        "path": str(path),
        "format": fmt,
        "start_ns": start,
        "end_ns": end,
        "duration_s": (end - start) / 1e9 if start is not None else 0.0,
        "topics": topics,
        "streams": [
            {"name": s.name, "count": len(s), "columns": list(s.columns), "rate_hz": round(s.rate_hz(), 6)}
            for s in log.streams.values()
        ],
        "warnings": list(log.warnings),
    }
