"""The layout of tables: our own Parquet logs (shared by the table reader and writer), and
text tables as lab software writes them (sniffed by the reader)."""

from __future__ import annotations

import codecs
import csv
import math
import re
from collections import Counter
from dataclasses import dataclass

PARQUET_MAGIC = b"PAR1"
#: Key of our JSON in the Parquet key-value metadata, and what it declares itself to be.
METADATA_KEY = "hrc_replay"
LAYOUT = "hrc-replay/long"
LAYOUT_VERSION = 1


# --------------------------------------------------------------------------- text tables
#
# How a CSV file from lab software is laid out: its encoding, the lines above the header (a
# title), the delimiter, the decimal mark, comment lines, and units after the column names.
# What the mapping's ``[table]`` does not say is sniffed here from the first lines.

#: Delimiters tried when the mapping names none, in order of preference on a tie.
DELIMITERS = (",", ";", "\t", "|")
#: Lines looked at to sniff the layout.
SNIFF_LINES = 50
#: Characters that commonly start a comment line in exports (for hints only).
COMMENT_CHARS = ("#", "%", "!")


@dataclass(frozen=True)
class Unit:
    """A unit we know: the SI unit it becomes, and the factor to it as a power of ten
    (exact on decimal text) or, for angles, a float factor."""

    si: str
    exp10: int = 0
    factor: float = 1.0


#: Units recognised after a column name, ``Fx (N)`` or ``x [mm]``; values are converted to SI.
UNITS: dict[str, Unit] = {
    "N": Unit("N"),
    "kN": Unit("N", 3),
    "N·m": Unit("N·m"),
    "N*m": Unit("N·m"),
    "N.m": Unit("N·m"),
    "N m": Unit("N·m"),
    "Nm": Unit("N·m"),
    "Nmm": Unit("N·m", -3),
    "N·mm": Unit("N·m", -3),
    "m": Unit("m"),
    "cm": Unit("m", -2),
    "mm": Unit("m", -3),
    "s": Unit("s"),
    "ms": Unit("s", -3),
    "us": Unit("s", -6),
    "µs": Unit("s", -6),
    "μs": Unit("s", -6),
    "ns": Unit("s", -9),
    "rad": Unit("rad"),
    "deg": Unit("rad", factor=math.pi / 180),
    "°": Unit("rad", factor=math.pi / 180),
    "m/s": Unit("m/s"),
    "mm/s": Unit("m/s", -3),
    "rad/s": Unit("rad/s"),
    "deg/s": Unit("rad/s", factor=math.pi / 180),
    "°/s": Unit("rad/s", factor=math.pi / 180),
    "m/s²": Unit("m/s²"),
    "m/s^2": Unit("m/s²"),
    "m/s2": Unit("m/s²"),
}
#: A unit in a time column's header gives the time unit: the ``[table] time_unit`` names.
TIME_UNIT_NAMES = {"s": "s", "ms": "ms", "us": "us", "µs": "us", "μs": "us", "ns": "ns"}

_UNIT_SUFFIX = re.compile(r"^(?P<name>.*?\S)\s*(?:\((?P<p>[^()]*)\)|\[(?P<b>[^\[\]]*)\])$")
_NUMBER = re.compile(r"^[+-]?(?:\d+(?:[.,]\d*)?|[.,]\d+)(?:[eE][+-]?\d+)?$")
_COMMA_DECIMAL = re.compile(r"^[+-]?\d*,\d+(?:[eE][+-]?\d+)?$")
_POINT_DECIMAL = re.compile(r"^[+-]?\d*\.\d+(?:[eE][+-]?\d+)?$")


def split_unit(name: str) -> tuple[str, str | None]:
    """``"Fx (N)"`` -> ``("Fx", "N")``; a name without a unit suffix -> ``(name, None)``."""
    m = _UNIT_SUFFIX.match(name.strip())
    if m is None:
        return name.strip(), None
    unit = (m.group("p") if m.group("p") is not None else m.group("b")).strip()
    return m.group("name").strip(), unit


def binary_problem(head: bytes) -> str | None:
    """Why the first bytes of a file are not text (NUL bytes, control characters), or None."""
    if not head:
        return None
    if head.startswith((codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE)):
        return None  # UTF-16 text, as some Windows software writes it
    if b"\0" in head:
        return "not a text table: the first KiB holds NUL bytes (a binary file?)"
    control = sum(1 for b in head if b < 32 and b not in b"\t\n\r\f\x1a")
    if control > len(head) // 20:
        return "not a text table: the first KiB holds control characters (a binary file?)"
    # valid UTF-8 is text; other bytes may be Latin-1 text, which decode_text reports
    return None


def decode_text(data: bytes) -> tuple[str, str | None, str | None]:
    """The file's text, or ``("", place, problem)`` when it is not UTF-8 (or UTF-16 with a BOM)."""
    if data.startswith((codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE)):
        try:
            return data.decode("utf-16"), None, None
        except UnicodeDecodeError as exc:
            return "", f"byte {exc.start}", "not valid UTF-16 text"
    try:
        return data.decode("utf-8-sig"), None, None
    except UnicodeDecodeError as exc:
        start = exc.start + (3 if data.startswith(codecs.BOM_UTF8) else 0)
        line = data.count(b"\n", 0, start) + 1
        column = start - (data.rfind(b"\n", 0, start) + 1) + 1
        problem = "not UTF-8 text (Latin-1 or Windows-1252? save the table as UTF-8)"
        return "", f"line {line}, byte {column} of the line", problem


@dataclass(frozen=True)
class TextLayout:
    """Where the header is and how cells are separated: ``skip_lines`` physical lines
    (blank ones included) come before the header, ``title`` of them not blank."""

    delimiter: str
    decimal: str
    skip_lines: int
    title: int
    comment: str | None
    delimiter_sniffed: bool
    title_sniffed: bool


def _fields(line: str, delimiter: str) -> list[str]:
    try:
        return next(csv.reader([line], delimiter=delimiter), [])
    except csv.Error:
        return line.split(delimiter)


_NOT_WORDS = frozenset({"nan", "na", "n/a", "null", "none", "inf", "-inf", "+inf", "infinity", "-infinity"})
_EXPONENT = re.compile(r"(?<=\d)[eE](?=[+-]?\d)")
_LETTER = re.compile(r"[^\W\d_]")


def _is_numeric_row(cells: list[str]) -> bool:
    """A row without words: numbers (perhaps split at the wrong delimiter) and missing values.
    A header, or a title, has a word in it."""
    filled = [c.strip() for c in cells if c.strip()]
    return bool(filled) and not any(
        c.lower() not in _NOT_WORDS and _LETTER.search(_EXPONENT.sub("", c)) for c in filled
    )


def _header_at(counts: list[int], rows: list[list[str]]) -> tuple[int, bool, int, int]:
    """(header index, whether it looks like one, field count, lines agreeing) for one
    delimiter: the header is the first line that has the field count most lines have, and
    has a word in it; the lines above it (a title) too. Without such a line, the first."""
    tail = counts[1:] or counts
    modal = Counter(tail).most_common(1)[0][0]
    agreeing = counts.count(modal)
    for i, n in enumerate(counts):
        if n == modal:
            if _is_numeric_row(rows[i]) or any(_is_numeric_row(r) for r in rows[:i]):
                break
            return i, True, modal, agreeing
    return 0, counts[0] == modal and not _is_numeric_row(rows[0]), modal, agreeing


def sniff(
    lines: list[str],
    delimiter: str | None = None,
    decimal: str | None = None,
    skip_rows: int | None = None,
    comment: str | None = None,
) -> TextLayout:
    """The layout of a text table from its first lines (physical lines, without line ends);
    what is given is kept, the rest sniffed."""
    start = skip_rows or 0
    # (physical index, line) of the lines that may be the title, header or data
    candidates = [
        (i, line)
        for i, line in enumerate(lines[start : start + SNIFF_LINES], start)
        if line.strip() and not (comment and line.lstrip().startswith(comment))
    ]
    if not candidates:
        return TextLayout(delimiter or ",", decimal or ".", start, 0, comment, delimiter is None, False)
    texts = [line for _, line in candidates]
    best: tuple[tuple[int, int, int, int, int], str, int] | None = None
    for rank, d in enumerate([delimiter] if delimiter else DELIMITERS):
        rows = [_fields(t, d) for t in texts]
        counts = [len(r) for r in rows]
        h, header_ok, modal, agreeing = _header_at(counts, rows)
        if skip_rows is not None:
            h, header_ok = 0, counts[0] == modal
        # more than one column, a header, the most lines that agree, the most columns
        score = (int(modal > 1), int(header_ok), agreeing - h, modal, -rank)
        if best is None or score > best[0]:
            best = (score, d, h)
    assert best is not None
    _, chosen, h = best
    if decimal is None:
        decimal = "."
        if chosen != ",":
            cells = [c.strip() for t in texts[h + 1 :] for c in _fields(t, chosen)]
            commas = any(_COMMA_DECIMAL.match(c) for c in cells)
            if commas and not any(_POINT_DECIMAL.match(c) for c in cells):
                decimal = ","
    skip = candidates[h][0]
    return TextLayout(chosen, decimal, skip, h, comment, delimiter is None, skip_rows is None and h > 0)


def toml_string(s: str) -> str:
    """``s`` as a TOML basic string, for hints (``"\\t"`` for a tab)."""
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"').replace("\t", "\\t") + '"'
