"""Tables as logs: reading CSV and Parquet files, writing Parquet (lossless) and CSV (wide).

``read_table`` tells the two formats apart by content, not by suffix: a Parquet file starts
with the bytes ``PAR1``; anything else is read as CSV, if it is text.

CSV as lab software writes it
    The file must be UTF-8 (a BOM is allowed) or UTF-16 with a BOM; a file whose first KiB
    holds NUL bytes or many control characters is "not a text table" and is never parsed,
    and one that is not UTF-8 is an error naming the line (no bytes of it are shown).
    What the mapping's ``[table]`` does not set is sniffed from the first 50 lines: the
    delimiter (``,`` ``;`` tab ``|``: the one for which most lines have the same number of
    fields, more than one, below a header line that has a word in it), lines above the
    header (a title: lines with another number of fields, none of them all numbers; the
    log's warnings say how many were skipped) and the decimal mark (``,`` when the
    delimiter is not ``,`` and the cells have decimal commas and no decimal points).
    ``skip_rows`` skips that many lines (blank ones too) above the header, ``comment``
    leaves out every line that starts with it. Decimal commas become points before any
    number is read, so values and times are exact as below.

Units after the names
    ``Fx (N)``, ``x [mm]``: names are matched (by conventions and by the mapping) without
    the unit, and a unit we know becomes the stream's, values converted to SI: N, kN;
    N·m (``Nm``, ``N*m``, ``N.m``), N·mm; m, cm, mm; s, ms, us, ns; rad, deg (``°``);
    m/s, mm/s; rad/s, deg/s; m/s² (``m/s^2``). Powers of ten shift the exponent of the
    decimal text (``12.5`` mm is the double nearest 0.0125, not ``12.5 / 1000``); degrees
    are multiplied by pi/180. Another unit is dropped from the name, with a warning, and
    the values are kept. A time column's unit (``Time (ms)``) is its time unit, unless
    ``[table] time_unit`` says otherwise. A ``[[stream]]`` entry that sets ``units`` or a
    ``scale`` takes its columns' values as they are. Where two names would become the
    same, both keep their units.

Time
    The time column is the one named by the mapping's ``[table] time_column`` (in its
    ``time_unit``, else the header's unit, else s), else the first of these present (names
    compared case-insensitively): ``t_ns`` (ns), ``time``, ``t``, ``timestamp``, ``time_s``
    (s), ``time_ms`` (ms), ``time_us`` (us), in the header's unit if it has one. Without
    one, the ``rate_hz`` argument (else ``[table] rate_hz``) gives samples at that rate
    from t = 0 (sample i at ``round(i * 1e9 / rate_hz)`` ns);
    with one, a rate is not used. Times become int64 nanoseconds exactly: decimal text
    (CSV) is converted digit by digit, so ``1700000000.123456789`` s is
    1700000000123456789 ns (finer than 1 ns rounds half to even); binary floats (a Parquet
    double column) become ``round(t * 1e9)`` for seconds, which is exact to the ns only up
    to about 52 days of log time; integers are scaled exactly; ISO 8601 date-times (CSV
    text without a zone is taken as UTC) and Parquet timestamp columns become ns since the
    Unix epoch, whatever the time unit says.

Streams, in this order of precedence (each column goes to one stream at most):

1. Mapping ``[[stream]]`` entries with ``columns = [...]`` (exact names, else a unique
   case-insensitive match): those columns become the stream ``name``. Six columns and a
   name ending in ``wrench`` get the canonical wrench columns ``fx fy fz tx ty tz``
   (units N, N·m), seven and ``pose`` the pose columns ``x y z qx qy qz qw``, six and
   ``twist`` the twist columns ``vx vy vz wx wy wz``; any other entry keeps its column
   names. ``scale`` multiplies every value, ``clock_offset_s`` (the entry's plus the
   mapping's) is added to the times, ``frame`` and ``units`` are set as given.
2. Headers ``<stream>:<column>`` (what ``write_csv`` writes, e.g. ``human/wrench:fx``)
   group into stream ``<stream>`` with column ``<column>`` (split at the last colon).
3. Conventions, case-insensitive, with an optional prefix joined by ``_``, ``.``, ``/`` or
   ``-`` that names the stream (``human_Fx`` -> ``human/wrench``; no prefix -> ``wrench``):
   ``Fx Fy Fz Tx Ty Tz`` (or ``Mx My Mz`` for the torques) -> wrench;
   ``x y z qx qy qz qw`` -> pose (``hand_x`` ... -> ``hand/pose``);
   ``vx vy vz wx wy wz`` -> twist. Only a complete set forms a stream.
4. Every other numeric column becomes a one-column stream under its own name. A column
   whose first non-empty cell is not a number is text: it is skipped, with a warning.

Header names are stripped of surrounding spaces; columns without a name (the index column
pandas writes) are skipped, with a warning. Streams whose columns are exactly the wrench,
pose or twist columns get the canonical SI units unless the mapping says otherwise.
Metadata gets ``source`` (the path as given) and ``mapping`` (the mapping file, if any);
whatever was skipped or dropped is listed in ``Log.warnings``.

Empty cells
    Empty cells and the usual missing-value tokens (``NaN``, ``NA``, ``N/A``, ``null``, ...)
    are NaN. A row whose cells are all empty for a stream is not a sample of that stream:
    a wide table can hold streams of different rates. A file with a header and no rows
    gives streams with no samples.

Errors
    Problems raise ``LogReadError``. A cell that is not a number, in a column that holds
    numbers, is reported as ``row R, column C`` with the value: R counts rows as a
    spreadsheet does, the header being row 1 and so the first data row row 2 (blank lines
    are not counted; title and comment lines are); in a Parquet file, which has no header
    row, the first row is row 1. Where a CSV's layout seems to be the trouble, the message
    says which ``[table]`` key would help (``1 column found; the delimiter looks like ';'
    — set [table] delimiter = ";"``; ``skip_rows``, ``decimal``, ``comment`` likewise).
    A CSV row with the wrong number of fields is reported the same way. With
    ``salvage=True`` every row before the first bad one is kept and the log returned, with
    what was dropped in ``Log.warnings``; for a Parquet file, the row groups before
    a damaged one. A truncated Parquet file has lost its footer, the index of everything in
    it, and cannot be salvaged: the error's place is ``footer`` (or the byte offset
    pyarrow names).

Parquet as written by ``write_parquet`` (lossless)
    One long table, one row per sample: ``stream`` (dictionary-encoded string), ``t_ns``
    (int64) and ``c0 .. c{k-1}`` (float64), k being the most columns any stream has; a
    stream's rows are contiguous, in the order of ``log.streams``, its j-th column in
    ``cj`` and the columns it does not have null. The file's key-value metadata
    ``hrc_replay`` holds JSON: per stream its name, columns, units, frame and number of
    rows, plus the events, segments and metadata of the log. Reading it back gives a log
    equal to the one written (NaN payloads and -0.0 too), and its metadata is exactly the
    stored one: ``source`` then is the provenance written with the log, not the Parquet
    path. Event data must be plain JSON data (lists, not tuples; string keys) to compare
    equal after the trip. The same log gives a byte-identical file (for one pyarrow
    version, which the file names in ``created_by``). A mapping does not apply to such a
    file: its streams are already canonical.

CSV as written by ``write_csv`` (for spreadsheets)
    One wide table: ``t_ns`` and one column ``<stream>:<column>`` per stream column, one row
    per distinct time (two samples of a stream at the same time get a row each), cells
    where a stream has no sample left empty. Floats are written in the shortest form that
    reads back to the same double, so values and times round-trip exactly, and the stream
    names and columns come back too. Not carried: units (canonical column sets get their
    SI units back), frames, events, segments, metadata, streams without columns, samples
    whose values are all NaN (they read as "no sample"), and the order of samples that are
    not in time order (rows are sorted by time).

Both writers write to a temporary file in the target's directory and rename it into place,
so a failed write leaves neither a partial file nor a damaged old one.
"""

from __future__ import annotations

import codecs
import json
import re
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from decimal import ROUND_HALF_EVEN, Context, Decimal, DecimalException
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from ..log import (
    POSE_COLUMNS,
    POSE_UNITS,
    TWIST_COLUMNS,
    TWIST_UNITS,
    WRENCH_COLUMNS,
    WRENCH_UNITS,
    Event,
    Log,
    Segment,
    Stream,
)
from .errors import LogReadError
from .mapping_spec import TIME_UNITS, MappingSpec, StreamRule, TableOptions
from .table_layout import (
    COMMENT_CHARS,
    LAYOUT,
    LAYOUT_VERSION,
    METADATA_KEY,
    PARQUET_MAGIC,
    SNIFF_LINES,
    TIME_UNIT_NAMES,
    UNITS,
    TextLayout,
    binary_problem,
    decode_text,
    sniff,
    split_unit,
    toml_string,
)
from .tabular_write import write_csv, write_parquet

__all__ = ["read_table", "write_csv", "write_parquet"]


#: Conventional time column names (compared lower-case), in order of preference, and their units.
TIME_COLUMNS = {
    "t_ns": "ns",
    "time": "s",
    "t": "s",
    "timestamp": "s",
    "time_s": "s",
    "time_ms": "ms",
    "time_us": "us",
}

#: Stream kinds recognised from column names: canonical columns, their units, and for each
#: canonical column the names it may have in a table (lower-case, first preferred).
_KINDS: tuple[tuple[str, tuple[str, ...], tuple[str, ...], tuple[tuple[str, ...], ...]], ...] = (
    (
        "wrench",
        WRENCH_COLUMNS,
        WRENCH_UNITS,
        (("fx",), ("fy",), ("fz",), ("tx", "mx"), ("ty", "my"), ("tz", "mz")),
    ),
    ("pose", POSE_COLUMNS, POSE_UNITS, tuple((c,) for c in POSE_COLUMNS)),
    ("twist", TWIST_COLUMNS, TWIST_UNITS, tuple((c,) for c in TWIST_COLUMNS)),
)
_CANONICAL_UNITS = {cols: units for _, cols, units, _ in _KINDS}
_PREFIX_SEPARATORS = "_./-"

#: Cell texts that mean "no value": pyarrow's defaults, also when padded with spaces.
_MISSING = frozenset(pacsv.ConvertOptions().null_values)
_INT64_MAX = np.iinfo(np.int64).max
_INT64_MIN = np.iinfo(np.int64).min
# exact decimal arithmetic for times: 40 digits hold any int64 ns with room to spare
_DECIMAL = Context(prec=40, rounding=ROUND_HALF_EVEN)


# --------------------------------------------------------------------------- reading


def read_table(
    path: str | Path,
    mapping: MappingSpec | None = None,
    rate_hz: float | None = None,
    salvage: bool = False,
) -> Log:
    """Read a CSV or Parquet file into a ``Log`` (see the module docstring for the formats).

    ``mapping`` names streams and the time column; ``rate_hz`` (which wins over the
    mapping's ``[table] rate_hz``) times a table that has no time column. Errors are
    ``LogReadError``; a bad cell is placed as ``row R, column C`` with the header as row 1,
    so the first data row of a CSV is row 2. ``salvage=True`` keeps the rows before the
    first bad one and lists what was dropped in ``Log.warnings``.
    """
    p = Path(path)
    if not p.exists():
        raise LogReadError(path, "", "file not found")
    if not p.is_file():
        raise LogReadError(path, "", "not a regular file")
    try:
        with p.open("rb") as f:
            head = f.read(len(PARQUET_MAGIC))
    except OSError as exc:
        raise LogReadError(path, "", f"cannot be opened: {exc.strerror or type(exc).__name__}") from None
    if not head:
        raise LogReadError(path, "", "file is empty")

    warnings: list[str] = []
    if head == PARQUET_MAGIC:
        pf = _open_parquet(p, path)
        table = _read_row_groups(pf, path, salvage, warnings)
        stored = (pf.schema_arrow.metadata or {}).get(METADATA_KEY.encode())
        if stored is not None:
            return _log_from_long_table(table, stored, pf.metadata.num_rows, path, warnings)
        text = None
    else:
        text = _read_csv(p, path, mapping.table if mapping else TableOptions())
        table = text.table
        if text.layout.title_sniffed:
            s = "s" if text.layout.title > 1 else ""
            warnings.append(
                f"{text.layout.title} line{s} above the header skipped (a title; [table] skip_rows sets this)"
            )
    return _log_from_wide_table(table, text, path, mapping, rate_hz, salvage, warnings)


@dataclass(frozen=True)
class _Bad:
    """The first cell of a column that cannot be read (or the first malformed row), at a
    0-based data row index."""

    row: int
    value: Any
    problem: str
    skipped: int = 0  # malformed rows pyarrow left out of the table, from ``row`` on


@dataclass
class _Group:
    """Table columns that together become one stream."""

    name: str
    sources: list[str]
    columns: tuple[str, ...]
    units: tuple[str, ...] = ()
    frame: str = ""
    scale: float = 1.0
    offset_ns: int = 0
    explicit: bool = False  # the mapping sets units or a scale: values are taken as they are


@dataclass
class _Text:
    """A CSV file as read: its table (all columns text), its layout, its first lines (for
    hints) and how its data rows are numbered."""

    table: pa.Table
    layout: TextLayout
    lines: list[str]
    header_row: int  # the header's row number: non-blank lines above it, plus one
    malformed: _Bad | None = None
    kept_rows: list[int] | None = None  # rows of the lines kept when comment lines are left out

    def row(self, index: int) -> int:
        """The row number of the data row at a 0-based index (the header being ``header_row``)."""
        if self.kept_rows is not None and index + 1 < len(self.kept_rows):
            return self.kept_rows[index + 1]
        return self.header_row + 1 + index


_LINE_END = re.compile(r"\r\n|\r|\n")


def _lines_with_ends(text: str) -> list[str]:
    return [line for line in re.split(r"(?<=\n)|(?<=\r)(?!\n)", text) if line]


def _arrow_problem(exc: Exception) -> str:
    """pyarrow's message, one line, without the row text it quotes."""
    first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
    first = re.sub(r"(got \d+)\s*:.*$", r"\1", first)
    first = re.sub(r"^(CSV parse error: [^:]*):.*$", r"\1", first)
    first = first.encode("ascii", "backslashreplace").decode("ascii")
    return first if len(first) <= 120 else first[:117] + "..."


def _read_csv(p: Path, path: str | Path, options: TableOptions) -> _Text:
    """All columns as text (decimal commas made points), the layout found, and the first
    row whose number of fields is wrong (left out of the table, as are any later ones).

    The file is decoded here, not by pyarrow, so that a file that is not text is never
    parsed and one that is not UTF-8 is an error that names the line."""
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise LogReadError(path, "", f"cannot be read: {exc.strerror or type(exc).__name__}") from None
    problem = binary_problem(data[:1024])
    if problem is not None:
        raise LogReadError(path, "", problem)
    text, place, problem = decode_text(data)
    if problem is not None:
        raise LogReadError(path, place or "", problem)
    if not text.strip():
        raise LogReadError(path, "", "no header row (the file holds no text)")

    skip = options.skip_rows or 0
    offset = _line_offset(text, skip)
    head = text[: offset + (1 << 16)]
    lines = _LINE_END.split(head)
    if len(head) < len(text):
        lines = lines[:-1]  # the last one may be cut
    lines = lines[: skip + SNIFF_LINES]
    layout = sniff(lines, options.delimiter, options.decimal, options.skip_rows, options.comment)
    offset = _line_offset(text, layout.skip_lines)
    if not text[offset:].strip():
        raise LogReadError(
            path, "[table] skip_rows", f"skips every line that holds text (skip_rows = {skip})"
        )
    header_row = sum(1 for line in _LINE_END.split(text[:offset]) if line.strip()) + 1
    body = text[offset:]
    kept_rows: list[int] | None = None
    if layout.comment:
        kept, kept_rows, row = [], [], header_row - 1
        for line in _lines_with_ends(body):
            if not line.strip():
                continue
            row += 1
            if not line.lstrip().startswith(layout.comment):
                kept.append(line)
                kept_rows.append(row)
        body = "".join(kept)
        if not body.strip():
            raise LogReadError(
                path, "", f"no header row (every line is blank or a {layout.comment!r} comment)"
            )
    plain_utf8 = not data.startswith((codecs.BOM_UTF8, codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE))
    source = data if offset == 0 and not layout.comment and plain_utf8 else body.encode("utf-8")

    invalid: list[tuple[int, int, int, str]] = []  # (row number, fields, expected, first character)

    def note(row: Any) -> str:
        # never raise here: pyarrow would print "Exception ignored" and go on
        try:
            first = str(row.text).lstrip()[:1]
            invalid.append((int(row.number), int(row.actual_columns), int(row.expected_columns), first))
        except Exception:  # noqa: BLE001
            invalid.append((-1, 0, 0, ""))
        return "skip"

    try:
        # the header first, so that every column can be read as text: numbers are then parsed
        # by us, which lets a bad cell be found and times be converted from their digits
        parse_header = pacsv.ParseOptions(delimiter=layout.delimiter, invalid_row_handler=lambda row: "skip")
        with pacsv.open_csv(pa.py_buffer(source), parse_options=parse_header) as reader:
            names = reader.schema.names
        convert = pacsv.ConvertOptions(column_types={n: pa.string() for n in names}, strings_can_be_null=True)
        parse = pacsv.ParseOptions(delimiter=layout.delimiter, invalid_row_handler=note)
        table = pacsv.read_csv(pa.py_buffer(source), parse_options=parse, convert_options=convert)
        if invalid:
            # pyarrow only numbers the rows it rejects when it reads on one thread
            invalid.clear()
            table = pacsv.read_csv(
                pa.py_buffer(source),
                read_options=pacsv.ReadOptions(use_threads=False),
                parse_options=parse,
                convert_options=convert,
            )
    except pa.ArrowInvalid as exc:
        if "Empty CSV file" in str(exc):
            raise LogReadError(path, "", "no header row (the file holds no text)") from None
        raise LogReadError(path, "", f"cannot be read as CSV: {_arrow_problem(exc)}") from None
    except (pa.ArrowException, OSError, ValueError) as exc:
        raise LogReadError(path, "", f"cannot be read as CSV: {_arrow_problem(exc)}") from None
    if layout.decimal == ",":
        table = pa.Table.from_arrays(
            [pc.replace_substring(col, ",", ".") for col in table.columns], names=table.column_names
        )
    out = _Text(table, layout, lines, header_row, kept_rows=kept_rows)
    if invalid:
        number, actual, expected, first = invalid[0]
        problem = f"{actual} fields where the header has {expected}"
        if first in COMMENT_CHARS and not layout.comment:
            problem += f"; a comment line? set [table] comment = {toml_string(first)}"
        # pyarrow numbers rows from the header, row 1; the rows before this one are all in the table
        out.malformed = _Bad(max(number - 2, 0), None, problem, skipped=len(invalid))
    return out


def _line_offset(text: str, n: int) -> int:
    """Where physical line ``n`` (0-based) of ``text`` starts; the end when it has fewer."""
    if n <= 0:
        return 0
    for i, m in enumerate(_LINE_END.finditer(text), 1):
        if i == n:
            return m.end()
    return len(text)


def _open_parquet(p: Path, path: str | Path) -> pq.ParquetFile:
    try:
        return pq.ParquetFile(p)
    except (pa.ArrowException, OSError) as exc:
        raise LogReadError(path, _parquet_place(exc, "footer"), f"damaged Parquet file: {exc}") from None
    except UnicodeDecodeError as exc:  # a damaged schema's names or metadata
        raise LogReadError(
            path, "footer", f"damaged Parquet file: text that is not UTF-8 ({exc.reason})"
        ) from None


def _parquet_place(exc: Exception, default: str) -> str:
    m = re.search(r"(?:offset|byte)\s+(\d+)", str(exc))
    return f"byte {m.group(1)}" if m else default


def _read_row_groups(pf: pq.ParquetFile, path: str | Path, salvage: bool, warnings: list[str]) -> pa.Table:
    # row group by row group, so that damage can be placed and the groups before it salvaged
    parts = []
    for i in range(pf.num_row_groups):
        try:
            parts.append(pf.read_row_group(i))
        except (pa.ArrowException, OSError) as exc:
            place = _parquet_place(exc, f"row group {i}")
            if not salvage:
                raise LogReadError(path, place, f"damaged Parquet data: {exc}") from None
            kept = sum(t.num_rows for t in parts)
            warnings.append(
                f"{place}: damaged Parquet data ({exc}); kept {kept} rows, "
                f"dropped {pf.metadata.num_rows - kept} from there on"
            )
            break
    if not parts:
        return pf.schema_arrow.empty_table()
    return pa.concat_tables(parts)


def _log_from_long_table(
    table: pa.Table, stored: bytes, total_rows: int, path: str | Path, warnings: list[str]
) -> Log:
    """A log from our own long layout (see ``write_parquet``)."""
    try:
        info = json.loads(stored)
        if info.get("layout") != LAYOUT or not isinstance(info.get("version"), int):
            raise ValueError(f"not the {LAYOUT} layout")
        if info["version"] > LAYOUT_VERSION:
            raise ValueError(f"layout version {info['version']} is newer than this reader's {LAYOUT_VERSION}")
        specs = info["streams"]
        if sum(int(s["rows"]) for s in specs) != total_rows:
            raise ValueError("stream row counts do not add up to the rows of the file")
        t_all = table.column("t_ns").to_numpy()
        width = max((len(s["columns"]) for s in specs), default=0)
        cols = [table.column(f"c{j}").to_numpy() for j in range(width)]
        streams, start = [], 0
        for s in specs:
            # a salvaged file may end inside a stream: that stream keeps what is there
            stop = min(start + int(s["rows"]), table.num_rows)
            n_cols = len(s["columns"])
            if n_cols:
                values = np.column_stack([c[start:stop] for c in cols[:n_cols]])
            else:
                values = np.empty((max(stop - start, 0), 0))
            columns, units = tuple(s["columns"]), tuple(s["units"])
            streams.append(Stream(s["name"], t_all[start:stop], values, columns, units, s["frame"]))
            start += int(s["rows"])
        metadata = dict(info["metadata"])
        events = [Event.from_json(e) for e in info["events"]]
        segments = [Segment.from_json(g) for g in info["segments"]]
    except (
        AttributeError,
        IndexError,
        KeyError,
        TypeError,
        ValueError,
        OverflowError,
        pa.ArrowException,
    ) as exc:
        # JSON of the wrong shape (a list for an object, a number for a list) lands here too, and
        # a number no int can hold (an event at t_ns = Infinity: OverflowError)
        what = f"no key {exc}" if isinstance(exc, KeyError) else str(exc)
        raise LogReadError(path, f"key-value metadata {METADATA_KEY!r}", f"not readable: {what}") from None
    return Log.from_streams(streams, events, segments, metadata, warnings)


def _log_from_wide_table(
    table: pa.Table,
    text: _Text | None,
    path: str | Path,
    mapping: MappingSpec | None,
    rate_hz: float | None,
    salvage: bool,
    warnings: list[str],
) -> Log:
    malformed = text.malformed if text is not None else None
    row_of: Callable[[int], int] = text.row if text is not None else (lambda i: i + 1)
    # "time, Fx, Fy" as spreadsheets write it: the names are what is between the spaces;
    # "Fx (N)" as lab software writes it: the name is matched without its unit
    table, units_of = _strip_units(table, warnings)
    names = [n for n in table.column_names if not n.startswith("__index_level_")]  # pandas' index
    seen: set[str] = set()
    for n in names:
        if n in seen:
            raise LogReadError(path, "header", f"column {n!r} appears more than once")
        seen.add(n)
    for n in [n for n in names if not n.strip()]:
        warnings.append(f"column {names.index(n) + 1} has no name; skipped")
    free = [n for n in names if n.strip()]  # columns not yet given to a stream

    time_name, factor = _find_time_column(free, mapping, path, units_of, text)
    if time_name is not None:
        free.remove(time_name)
        t_ns, t_bad = _to_ns(table.column(time_name), factor)
    else:
        rate = rate_hz if rate_hz is not None else (mapping.table.rate_hz if mapping else None)
        if rate is None:
            hint = _layout_hint(names, text)
            problem = (
                f"no time column ({', '.join(TIME_COLUMNS)}) and no rate given (rate_hz or [table] rate_hz)"
            )
            raise LogReadError(path, "header", f"no time column: {hint}" if hint else problem)
        if not rate > 0:
            raise LogReadError(path, "", f"rate must be positive, not {rate!r}")
        t_ns = np.rint(np.arange(table.num_rows, dtype=np.float64) * 1e9 / rate).astype(np.int64)
        t_bad = None

    global_offset = mapping.offset_ns(None) if mapping else 0
    groups = _mapped_groups(free, names, mapping, path, text)
    for g in _colon_groups(free) + _convention_groups(free):
        g.offset_ns = global_offset
        groups.append(g)

    # every column a stream reads, with its first unreadable cell
    values: dict[str, np.ndarray] = {}
    bads: list[tuple[int, int, str, _Bad]] = []  # (row, column position, column, what)
    if malformed is not None:
        # position -1: the malformed row is not in the table, so it comes before the row now at its index
        bads.append((malformed.row, -1, "", malformed))
    if t_bad is not None:
        bads.append((t_bad.row, names.index(time_name), str(time_name), t_bad))
    layout = text.layout if text is not None else None
    for g in groups:
        for name in g.sources:
            unit = None if g.explicit else UNITS.get(units_of.get(name, ""))
            values[name], bad = _to_float(table.column(name), unit.exp10 if unit else 0)
            if unit is not None and unit.factor != 1.0:
                values[name] = values[name] * unit.factor
            if bad is not None:
                bads.append((bad.row, names.index(name), name, _with_hint(bad, layout)))
    for name in list(free):
        unit = UNITS.get(units_of.get(name, ""))
        v, bad = _to_float(table.column(name), unit.exp10 if unit else 0)
        if bad is not None and bad.row == _first_filled(table.column(name)):
            hint = _cell_hint(bad.value, layout)
            shown = f"{_show(bad.value)} in row {row_of(bad.row)}{'; ' + hint if hint else ''}"
            warnings.append(f"column {name!r} holds text ({shown}); skipped")
            continue
        if unit is not None and unit.factor != 1.0:
            v = v * unit.factor
        values[name] = v
        if bad is not None:
            bads.append((bad.row, names.index(name), name, _with_hint(bad, layout)))
        groups.append(_Group(name, [name], (name,), offset_ns=global_offset))

    n_rows = table.num_rows
    if bads:
        row, _, column, bad = min(bads, key=lambda b: (b[0], b[1]))
        place = f"row {row_of(row)}, column {column}" if column else f"row {row_of(row)}"
        if not salvage:
            raise LogReadError(path, place, bad.problem)
        dropped = n_rows - row + (malformed.skipped if malformed else 0)
        warnings.append(f"{place}: {bad.problem}; kept {row} rows, dropped {dropped} from there on")
        n_rows = row

    streams: dict[str, Stream] = {}
    for g in groups:
        if g.name in streams:
            raise LogReadError(path, "header", f"two sets of columns make a stream named {g.name!r}")
        v = np.column_stack([values[s][:n_rows] for s in g.sources])
        t = t_ns[:n_rows]
        # a row where all of this stream's cells are empty holds samples of other streams only
        keep = ~np.isnan(v).all(axis=1)
        if not keep.all():
            v, t = v[keep], t[keep]
        if g.scale != 1.0:
            v = v * g.scale
        if g.offset_ns:
            t = t + np.int64(g.offset_ns)
        units = g.units or _CANONICAL_UNITS.get(g.columns, ())
        header_units = [UNITS[u].si if u in UNITS else "" for u in (units_of.get(s, "") for s in g.sources)]
        if not g.explicit and any(header_units):
            base = units if len(units) == len(g.sources) else ("",) * len(g.sources)
            units = tuple(h or b for h, b in zip(header_units, base, strict=True))
        streams[g.name] = Stream(g.name, t, v, g.columns, units, g.frame)

    metadata: dict[str, Any] = {"source": str(path)}
    if mapping is not None and mapping.source:
        metadata["mapping"] = mapping.source
    return Log(streams, metadata=metadata, warnings=tuple(warnings))


def _match(names: list[str], wanted: str) -> str | None:
    """``wanted`` among ``names``: exactly, else case-insensitively when that is unambiguous;
    then the same without its unit suffix (``"Fx (N)"`` finds ``Fx``)."""
    for w in dict.fromkeys((wanted, split_unit(wanted)[0])):
        if w in names:
            return w
        hits = [n for n in names if n.lower() == w.lower()]
        if len(hits) == 1:
            return hits[0]
    return None


def _strip_units(table: pa.Table, warnings: list[str]) -> tuple[pa.Table, dict[str, str]]:
    """Names stripped of spaces and of a unit suffix (``Fx (N)`` -> ``Fx``, unless that makes
    two names the same), and each stripped column's unit."""
    raw = [n.strip() for n in table.column_names]
    split = [split_unit(n) for n in raw]
    count = Counter(base for base, _ in split)
    names, units = [], {}
    for n, (base, unit) in zip(raw, split, strict=True):
        if unit is None or count[base] > 1 or (base != n and base in raw):
            names.append(n)
            continue
        names.append(base)
        units[base] = unit
        if unit not in UNITS and unit not in TIME_UNIT_NAMES:
            warnings.append(
                f"column {n!r}: unit {unit!r} is not one we know; values kept as they are, no unit"
            )
    return table.rename_columns(names), units


def _show(value: Any) -> str:
    """A cell for a message: its repr, cut short."""
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _cell_hint(value: Any, layout: TextLayout | None) -> str:
    """Which ``[table]`` key would let this cell be read."""
    if layout is None or not isinstance(value, str):
        return ""
    cell = value.strip()
    if (
        layout.decimal == "."
        and layout.delimiter != ","
        and re.fullmatch(r"[+-]?\d*,\d+([eE][+-]?\d+)?", cell)
    ):
        return 'decimal commas? set [table] decimal = ","'
    if not layout.comment and cell[:1] in COMMENT_CHARS:
        return f"a comment line? set [table] comment = {toml_string(cell[0])}"
    return ""


def _with_hint(bad: _Bad, layout: TextLayout | None) -> _Bad:
    hint = _cell_hint(bad.value, layout)
    if bad.problem.startswith("not a number") and bad.value is not None:
        bad = _Bad(bad.row, bad.value, f"not a number: {_show(bad.value)}", bad.skipped)
    return _Bad(bad.row, bad.value, f"{bad.problem}; {hint}", bad.skipped) if hint else bad


def _layout_hint(names: list[str], text: _Text | None) -> str:
    """When a CSV's columns are not what was expected: which ``[table]`` key would help."""
    if text is None:
        return ""
    layout = text.layout
    free = sniff(text.lines, None, None, None, layout.comment)
    header = text.lines[free.skip_lines] if free.skip_lines < len(text.lines) else ""
    found = len(names)
    s = "" if found == 1 else "s"
    if free.delimiter != layout.delimiter and len(_fields_of(header, free.delimiter)) > 1:
        return (
            f"{found} column{s} found; the delimiter looks like {free.delimiter!r} — "
            f"set [table] delimiter = {toml_string(free.delimiter)}"
        )
    # a header further down: a line whose cells name a time column
    for i in range(layout.skip_lines + 1, min(len(text.lines), layout.skip_lines + 20)):
        cells = [split_unit(c)[0].lower() for c in _fields_of(text.lines[i], layout.delimiter)]
        if any(c in TIME_COLUMNS for c in cells):
            return f"line {i + 1} looks like the header — set [table] skip_rows = {i}"
    return ""


def _fields_of(line: str, delimiter: str) -> list[str]:
    return [c for c in line.split(delimiter)] if line else []


def _find_time_column(
    free: list[str],
    mapping: MappingSpec | None,
    path: str | Path,
    units_of: dict[str, str],
    text: _Text | None,
) -> tuple[str | None, int]:
    """The time column and its ns per unit: the mapping's ``time_unit``, else the header's
    unit (``Time (ms)``), else the unit of the conventional name."""
    if mapping is not None and mapping.table.time_column:
        name = _match(free, mapping.table.time_column)
        if name is None:
            hint = _layout_hint(free, text)
            problem = f"no time column {mapping.table.time_column!r} (named by {mapping.source})"
            raise LogReadError(path, "header", f"{problem}: {hint}" if hint else problem)
        unit = mapping.table.time_unit or TIME_UNIT_NAMES.get(units_of.get(name, ""), "s")
        return name, TIME_UNITS[unit]
    for conventional, unit in TIME_COLUMNS.items():
        name = _match(free, conventional)
        if name is not None:
            return name, TIME_UNITS[TIME_UNIT_NAMES.get(units_of.get(name, ""), unit)]
    return None, 1


def _mapped_groups(
    free: list[str], names: list[str], mapping: MappingSpec | None, path: str | Path, text: _Text | None
) -> list[_Group]:
    groups: list[_Group] = []
    if mapping is None:
        return groups
    for i, rule in enumerate(mapping.streams):
        if not rule.columns:  # a topic rule, for bags
            continue
        where = f"[[stream]] entry {i + 1} ({rule.name})"
        sources = []
        for c in rule.columns:
            found = _match(free, c)
            if found is None:
                taken = " (the time column or another entry has it)" if _match(names, c) else ""
                problem = f"{where} of {mapping.source}: no free column {c!r}{taken}"
                hint = "" if taken else _layout_hint(names, text)
                raise LogReadError(path, "header", f"{problem}; {hint}" if hint else problem)
            free.remove(found)
            sources.append(found)
        if rule.units and len(rule.units) != len(rule.columns):
            raise LogReadError(
                path, "header", f"{where}: {len(rule.units)} units for {len(rule.columns)} columns"
            )
        columns, units = _rule_columns(rule)
        groups.append(
            _Group(
                rule.name,
                sources,
                columns,
                tuple(rule.units) or units,
                rule.frame or "",
                rule.scale,
                mapping.offset_ns(rule),
                explicit=bool(rule.units) or rule.scale != 1.0,
            )
        )
    return groups


def _rule_columns(rule: StreamRule) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """Canonical columns (and units) when the entry's size and name say which kind it is."""
    for kind, columns, units, _ in _KINDS:
        if len(rule.columns) == len(columns) and rule.name.endswith(kind):
            return columns, units
    return tuple(rule.columns), ()


def _colon_groups(free: list[str]) -> list[_Group]:
    by_stream: dict[str, list[str]] = {}
    for n in list(free):
        stream, sep, column = n.rpartition(":")
        if sep and stream and column:
            by_stream.setdefault(stream, []).append(n)
            free.remove(n)
    return [_Group(s, cols, tuple(c.rpartition(":")[2] for c in cols)) for s, cols in by_stream.items()]


def _convention_groups(free: list[str]) -> list[_Group]:
    groups: list[_Group] = []
    for kind, columns, _, aliases in _KINDS:
        # (prefix, canonical index) -> (alias preference, column): the preferred name wins
        found: dict[tuple[str, int], tuple[int, str]] = {}
        for n in free:
            low = n.lower()
            for idx, names in enumerate(aliases):
                for pref, alias in enumerate(names):
                    prefix = _prefix_of(low, alias)
                    if prefix is not None and ((prefix, idx) not in found or pref < found[(prefix, idx)][0]):
                        found[(prefix, idx)] = (pref, n)
        for prefix in sorted({p for p, _ in found}):
            sources = [found[(prefix, idx)][1] for idx in range(len(columns)) if (prefix, idx) in found]
            if len(sources) < len(columns) or any(s not in free for s in sources):
                continue  # an incomplete set: its columns stay one-column streams
            for s in sources:
                free.remove(s)
            groups.append(_Group(f"{prefix}/{kind}" if prefix else kind, sources, columns))
    return groups


def _prefix_of(low: str, alias: str) -> str | None:
    """The stream prefix of a lower-case column name for a conventional name, or None."""
    if low == alias:
        return ""
    if len(low) > len(alias) + 1 and low.endswith(alias) and low[-len(alias) - 1] in _PREFIX_SEPARATORS:
        return low[: -len(alias) - 1]
    return None


def _first_filled(col: pa.ChunkedArray) -> int:
    """Index of the first cell that is not empty (for text, not a missing-value token)."""
    for i, cell in enumerate(col.to_pylist()):
        if cell is not None and not (isinstance(cell, str) and cell.strip() in _MISSING):
            return i
    return -1


def _to_float(col: pa.ChunkedArray, exp10: int = 0) -> tuple[np.ndarray, _Bad | None]:
    """The column as float64 (empty -> NaN) and its first cell that is not a number.

    ``exp10`` scales by a power of ten (a unit like mm to m): on decimal text the exponent
    is shifted before the text is converted, so ``12.5`` mm is the double nearest 0.0125."""
    if pa.types.is_dictionary(col.type):
        col = col.cast(col.type.value_type)
    typ = col.type
    if pa.types.is_string(typ) or pa.types.is_large_string(typ):
        try:
            if not exp10:
                return pc.cast(col, pa.float64()).to_numpy(), None
            if not pc.any(pc.match_substring_regex(col, "[eE]")).as_py():
                shifted = pc.binary_join_element_wise(col, f"e{exp10}", "", null_handling="emit_null")
                return pc.cast(shifted, pa.float64()).to_numpy(), None
        except pa.ArrowInvalid:
            pass  # some cell is not a number as pyarrow reads them: find it, cell by cell
        out = np.full(len(col), np.nan)
        for i, cell in enumerate(col.to_pylist()):
            if cell is None or cell.strip() in _MISSING:
                continue
            try:
                out[i] = float(Decimal(cell.strip()).scaleb(exp10)) if exp10 else float(cell)
            except (ValueError, ArithmeticError):
                return out, _Bad(i, cell, f"not a number: {_show(cell)}")
        return out, None
    numeric = (pa.types.is_integer, pa.types.is_floating, pa.types.is_boolean, pa.types.is_null)
    if any(is_kind(typ) for is_kind in numeric):
        v = pc.cast(col, pa.float64()).to_numpy()
        if exp10 > 0:
            v = v * 10.0**exp10
        elif exp10 < 0:
            v = v / 10.0**-exp10  # one rounding: the double nearest the exact quotient
        return v, None
    return np.full(len(col), np.nan), _Bad(0, None, f"holds {typ}, not numbers")


def _to_ns(col: pa.ChunkedArray, factor: int) -> tuple[np.ndarray, _Bad | None]:
    """A time column as int64 ns (``factor`` ns per unit) and its first unreadable cell."""
    typ = col.type
    if col.null_count:
        first = int(np.argmax(pc.is_null(col).to_numpy(zero_copy_only=False)))
        bad: _Bad | None = _Bad(first, None, "no time")
    else:
        bad = None
    if pa.types.is_timestamp(typ):
        ns = pc.fill_null(pc.cast(col, pa.timestamp("ns", typ.tz)).cast(pa.int64()), 0)
        return ns.to_numpy().astype(np.int64), bad
    if pa.types.is_integer(typ):
        return _scale_ints(pc.fill_null(pc.cast(col, pa.int64()), 0).to_numpy(), factor, bad)
    if pa.types.is_floating(typ):
        # a binary float has no digits to read: round(t * factor), exact to 1 ns while
        # |t * factor| < 2**52
        v = col.to_numpy() * float(factor)
        wrong = ~np.isfinite(v) | (np.abs(v) >= 2.0**63)
        if wrong.any():
            i = int(np.argmax(wrong))
            if bad is None or i < bad.row:
                bad = _Bad(i, col[i].as_py(), f"not a time: {col[i].as_py()!r}")
            v[wrong] = 0.0
        return np.rint(v).astype(np.int64), bad
    if pa.types.is_string(typ) or pa.types.is_large_string(typ):
        arr = col.combine_chunks()
        if bad is None:
            try:
                return _scale_ints(pc.cast(arr, pa.int64()).to_numpy(), factor, None)
            except pa.ArrowInvalid:
                pass
            fast = _fixed_point_to_ns(arr, factor)
            if fast is None:
                fast = _iso_to_ns(arr)
            if fast is not None:
                return fast, None
        return _decimal_cells_to_ns(arr.to_pylist(), factor)
    return np.zeros(len(col), dtype=np.int64), _Bad(0, None, f"holds {typ}, not times")


def _scale_ints(v: np.ndarray, factor: int, bad: _Bad | None) -> tuple[np.ndarray, _Bad | None]:
    if factor == 1:
        return v.astype(np.int64), bad
    wrong = np.abs(v) > _INT64_MAX // factor
    if wrong.any():
        i = int(np.argmax(wrong))
        if bad is None or i < bad.row:
            bad = _Bad(i, int(v[i]), _out_of_range(int(v[i])))
        v = np.where(wrong, 0, v)
    return v.astype(np.int64) * np.int64(factor), bad


def _out_of_range(value: Any) -> str:
    return f"time {value!r} is out of the int64 ns range (is the time unit right? see [table] time_unit)"


def _fixed_point_to_ns(arr: pa.Array, factor: int) -> np.ndarray | None:
    """Decimal texts like ``-12.345`` as exact ns, vectorised; None when some cell needs the slow path."""
    digits = len(str(factor)) - 1  # factor is a power of ten
    parts = pc.extract_regex(arr, r"^(?P<sign>-?)(?P<whole>\d{1,18})(?:\.(?P<frac>\d*))?$")
    if parts.null_count:
        return None  # not all cells are plain decimals
    frac = parts.field("frac")
    if len(arr) and pc.max(pc.utf8_length(frac)).as_py() > digits:
        return None  # finer than 1 ns: rounding is left to Decimal
    whole = pc.cast(parts.field("whole"), pa.int64()).to_numpy()
    if len(whole) and whole.max() > (_INT64_MAX - factor) // factor:
        return None
    if digits:
        fraction = pc.cast(pc.utf8_rpad(frac, width=digits, padding="0"), pa.int64()).to_numpy()
    else:
        fraction = np.zeros(len(arr), dtype=np.int64)
    ns = whole * np.int64(factor) + fraction
    negative = pc.equal(parts.field("sign"), "-").to_numpy(zero_copy_only=False)
    return np.where(negative, -ns, ns)


def _iso_to_ns(arr: pa.Array) -> np.ndarray | None:
    """ISO 8601 date-times (``2024-05-01T12:00:00.25``, naive = UTC, or with an offset) as ns, or None."""
    for zone in (None, "UTC"):  # pyarrow parses either all-naive or all-zoned texts
        try:
            return pc.cast(arr, pa.timestamp("ns", zone)).cast(pa.int64()).to_numpy()
        except pa.ArrowInvalid:
            continue
    return None


def _decimal_cells_to_ns(cells: list[str | None], factor: int) -> tuple[np.ndarray, _Bad | None]:
    out = np.zeros(len(cells), dtype=np.int64)
    for i, cell in enumerate(cells):
        if cell is None or cell.strip() in _MISSING:
            return out, _Bad(i, cell, "no time")
        try:
            ns = int(
                _DECIMAL.multiply(_DECIMAL.create_decimal(cell.strip()), factor).to_integral_value(
                    rounding=ROUND_HALF_EVEN, context=_DECIMAL
                )
            )
        except (DecimalException, ValueError, OverflowError):  # Overflow, InvalidOperation...
            return out, _Bad(i, cell, f"not a time: {cell!r}")
        if not _INT64_MIN <= ns <= _INT64_MAX:
            return out, _Bad(i, cell, _out_of_range(cell))
        out[i] = ns
    return out, None
