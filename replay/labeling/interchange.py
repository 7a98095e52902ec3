"""Segments to and from CSV: ``start_s, end_s, label, annotator, confidence, note``.

Times are seconds from the log's start (``origin_ns``), as spreadsheets and most annotation
tools write them; they are converted to and from int64 ns exactly for decimal text with up
to nine decimals.
"""

from __future__ import annotations

import csv
from decimal import Decimal, InvalidOperation
from pathlib import Path

from ..atomic import write_atomic
from ..log import Segment

CSV_COLUMNS = ("start_s", "end_s", "label", "annotator", "confidence", "note")


def _ns(text: str, origin_ns: int, where: str) -> int:
    try:
        return origin_ns + int((Decimal(text.strip()) * 1_000_000_000).to_integral_value())
    except (InvalidOperation, ValueError):
        raise ValueError(f"{where}: not a time in seconds: {text!r}") from None


def read_segments_csv(path: str | Path, origin_ns: int = 0) -> list[Segment]:
    """Segments from a CSV file; errors name the file, the row and the column."""
    p = Path(path)
    with open(p, newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    out = []
    for i, row in enumerate(rows, start=2):  # the header is row 1
        missing = [c for c in ("start_s", "end_s", "label") if not (row.get(c) or "").strip()]
        if missing:
            raise ValueError(f"{p}: row {i}, column {missing[0]}: empty")
        conf = (row.get("confidence") or "").strip()
        try:
            confidence = float(conf) if conf else None
        except ValueError:
            raise ValueError(f"{p}: row {i}, column confidence: not a number: {conf!r}") from None
        out.append(
            Segment(
                _ns(row["start_s"], origin_ns, f"{p}: row {i}, column start_s"),
                _ns(row["end_s"], origin_ns, f"{p}: row {i}, column end_s"),
                row["label"].strip(),
                (row.get("annotator") or "").strip(),
                confidence,
                row.get("note") or "",
            )
        )
    return out


def _seconds(ns: int) -> str:
    return str((Decimal(ns) / 1_000_000_000).normalize()) if ns else "0"


def write_segments_csv(segments: list[Segment], path: str | Path, origin_ns: int = 0) -> None:
    """Segments to a CSV file (atomically), times in seconds from ``origin_ns``."""
    import io

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for s in segments:
        w.writerow(
            [
                _seconds(s.start_ns - origin_ns),
                _seconds(s.end_ns - origin_ns),
                s.label,
                s.annotator,
                "" if s.confidence is None else repr(s.confidence),
                s.note,
            ]
        )
    write_atomic(path, buf.getvalue())
