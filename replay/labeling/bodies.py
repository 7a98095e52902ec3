"""The JSON the labelling page sends and receives, checked field by field.

Every body is refused with a ``BadBody`` naming the field and the problem before anything is
stored: unknown fields, wrong types, times that are not integers of ns, labels outside the
label set, overlaps (``replay.labeling.validate``). Times of segments are absolute int64 log
time in ns, given as JSON integers or as strings of digits (a browser cannot write an int64
exactly as a JSON number); replies add ``start_rel_ns`` / ``end_rel_ns``, ns from the log's
start, which a browser can hold exactly.
"""

from __future__ import annotations

import json
import re
from typing import Any

from ..log import Segment
from ..readers.errors import one_line
from .schema import LabelSet, validate
from .store import LabelDoc

MAX_SEGMENTS = 10_000
MAX_NOTE = 2_000
_INT = re.compile(r"^-?[0-9]{1,20}$")
_SEGMENT_KEYS = {"start_ns", "end_ns", "label", "confidence", "note", "suggested"}


class BadBody(ValueError):
    """A request body that cannot be used, with the reason: one printable line, in which the
    body's own text is quoted only as far as it is printable (the rest shows as "?")."""

    def __init__(self, message: str) -> None:
        super().__init__(one_line(message))


def parse_json(raw: bytes) -> dict[str, Any]:
    try:
        body = json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise BadBody(f"the body is not UTF-8 text (byte {exc.start})") from None
    except RecursionError:
        raise BadBody("the body is not JSON this server reads: it is nested too deeply") from None
    except ValueError as exc:  # JSONDecodeError, and an integer of more digits than Python converts
        raise BadBody(f"the body is not JSON: {exc}") from None
    if not isinstance(body, dict):
        raise BadBody(f"the body must be a JSON object, not {type(body).__name__}")
    return body


def _only(d: dict, allowed: set[str], where: str) -> None:
    extra = sorted(set(d) - allowed)
    if extra:
        raise BadBody(f"{where}: unknown field {extra[0]!r} (allowed: {', '.join(sorted(allowed))})")


def _int(v: Any, where: str) -> int:
    if isinstance(v, bool) or not (isinstance(v, int) or isinstance(v, str) and _INT.match(v)):
        raise BadBody(f"{where}: must be an integer (ns), as a number or a string of digits, not {v!r}")
    n = int(v)
    if not -(2**63) <= n < 2**63:
        raise BadBody(f"{where}: {n} does not fit int64")
    return n


def based_on(body: dict[str, Any]) -> int:
    if "based_on_version" not in body:
        raise BadBody("based_on_version: missing (the version these labels were edited from)")
    v = body["based_on_version"]
    if isinstance(v, bool) or not isinstance(v, int) or v < 0:
        raise BadBody(f"based_on_version: must be an integer >= 0, not {v!r}")
    return v


def _segment(d: Any, i: int, annotator: str) -> tuple[Segment, bool]:
    where = f"segments[{i}]"
    if not isinstance(d, dict):
        raise BadBody(f"{where}: must be an object")
    _only(d, _SEGMENT_KEYS, where)
    for key in ("start_ns", "end_ns", "label"):
        if key not in d:
            raise BadBody(f"{where}.{key}: missing")
    if not isinstance(d["label"], str):
        raise BadBody(f"{where}.label: must be a string")
    conf = d.get("confidence")
    if conf is not None and (
        isinstance(conf, bool) or not isinstance(conf, int | float) or not 0 <= conf <= 1
    ):
        raise BadBody(f"{where}.confidence: must be a number from 0 to 1 or null, not {conf!r}")
    note = d.get("note", "")
    if not isinstance(note, str) or len(note) > MAX_NOTE:
        raise BadBody(f"{where}.note: must be a string of at most {MAX_NOTE} characters")
    suggested = d.get("suggested", False)
    if not isinstance(suggested, bool):
        raise BadBody(f"{where}.suggested: must be true or false")
    seg = Segment(
        _int(d["start_ns"], f"{where}.start_ns"),
        _int(d["end_ns"], f"{where}.end_ns"),
        d["label"],
        annotator,
        None if conf is None else float(conf),
        note,
    )
    return seg, suggested


def labels_doc(
    body: dict[str, Any], log_id: str, annotator: str, label_set: LabelSet, start_ns: int, end_ns: int
) -> LabelDoc:
    """The ``PUT /labels`` body as the ``LabelDoc`` to save (its version: the one it is based on)."""
    _only(body, {"based_on_version", "segments"}, "body")
    version = based_on(body)
    segs = body.get("segments")
    if not isinstance(segs, list):
        raise BadBody("segments: missing, or not a list")
    if len(segs) > MAX_SEGMENTS:
        raise BadBody(f"segments: {len(segs)} segments, at most {MAX_SEGMENTS}")
    pairs = sorted((_segment(d, i, annotator) for i, d in enumerate(segs)), key=lambda p: p[0].start_ns)
    segments = [p[0] for p in pairs]
    problems = validate(segments, label_set, start_ns, end_ns)
    if problems:
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        raise BadBody(f"segments: {problems[0]}{more}")
    return LabelDoc(
        log_id, annotator, tuple(segments), version, label_set.name, suggested=tuple(p[1] for p in pairs)
    )


def doc_json(doc: LabelDoc, origin_ns: int) -> dict[str, Any]:
    """A ``LabelDoc`` as the page reads it: absolute ns plus ns from ``origin_ns``."""
    suggested = list(doc.suggested) + [False] * (len(doc.segments) - len(doc.suggested))
    return {
        "log_id": doc.log_id,
        "annotator": doc.annotator,
        "version": doc.version,
        "label_set": doc.label_set,
        "note": doc.note,
        "origin_ns": str(origin_ns),
        "segments": [
            {
                "start_ns": s.start_ns,
                "end_ns": s.end_ns,
                "start_rel_ns": s.start_ns - origin_ns,
                "end_rel_ns": s.end_ns - origin_ns,
                "label": s.label,
                "confidence": s.confidence,
                "note": s.note,
                "suggested": bool(flag),
            }
            for s, flag in zip(doc.segments, suggested, strict=True)
        ],
    }
