"""``replay recover``: a valid, fully indexed log from a damaged one.

The damaged log is read with salvage (every chunk, bag chunk or sqlite row that can still be
read; see ``docs/reading-logs.md``, "Damaged files") and written again with our writers, so
the result has a complete summary, chunk index and statistics, as ``mcap recover`` gives.
What could not be read is listed in ``Recovery.lost``; the new file reads without them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from .errors import LogReadError
from .writers import FORMATS, write_log

#: output formats by suffix; anything else is MCAP (a ROS2 bag directory needs ``fmt="ros2"``)
_SUFFIXES = {".mcap": "mcap", ".bag": "ros1", ".parquet": "parquet", ".pq": "parquet"}


@dataclass
class Recovery:
    """What ``recover`` wrote: samples per stream, events, and what the damaged file lost."""

    src: Path
    dst: Path
    fmt: str
    samples: dict[str, int] = field(default_factory=dict)
    events: int = 0
    lost: list[str] = field(default_factory=list)
    #: warnings about the data itself (gaps, frames), which the recovered file gives as well
    notes: list[str] = field(default_factory=list)

    @property
    def total(self) -> int:
        return sum(self.samples.values())


def recover_format(dst: str | Path) -> str:
    """The output format for ``dst``: from its suffix (``.mcap``, ``.bag``, ``.parquet``), else MCAP."""
    return _SUFFIXES.get(Path(dst).suffix.lower(), "mcap")


def _same_place(src: Path, dst: Path) -> bool:
    s, d = src.resolve(), dst.resolve()
    return d == s or (s.name == "metadata.yaml" and d == s.parent) or (s.is_dir() and s in d.parents)


def recover(src: str | Path, dst: str | Path, fmt: str | None = None, mapping=None) -> Recovery:
    """Read ``src`` with salvage and write what was readable to ``dst`` (``fmt``, default by suffix).

    Raises ``ValueError`` when ``dst`` would overwrite ``src`` (or land inside a bag directory
    ``src``) or ``fmt`` is unknown, and ``LogReadError`` when nothing of ``src`` is readable.
    """
    from . import open_log

    src, dst = Path(src), Path(dst)
    fmt = fmt or recover_format(dst)
    if fmt not in FORMATS:
        raise ValueError(f"--format must be one of {', '.join(FORMATS)}, not {fmt!r}")
    if _same_place(src, dst):
        raise ValueError(f"{dst}: the output would overwrite the input; recover writes a new file")
    log = open_log(src, mapping=mapping, salvage=True)
    if not log.streams and not log.events:
        why = log.warnings[0] if log.warnings else "it holds no messages"
        raise LogReadError(src, "", f"nothing readable to recover ({' '.join(str(why).split())})")
    write_log(log, dst, fmt)
    # read the new file back: it must read without damage; the warnings it gives too are about
    # the data (gaps, frame changes), the others say what the damaged file lost
    again = set(open_log(dst, mapping=mapping).warnings)
    return Recovery(
        src,
        dst,
        fmt,
        {name: len(s) for name, s in log.streams.items()},
        len(log.events),
        [w for w in log.warnings if w not in again],
        [w for w in log.warnings if w in again],
    )
