"""Segments to and from Label Studio's JSON export of TimeSeries labelling tasks.

The file is a list of tasks; each task's ``annotations[].result[]`` (and ``predictions[].result[]``)
hold items of ``type`` ``"timeserieslabels"`` whose ``value`` is ``{start, end, instant: false,
timeserieslabels: [label]}``. Other result types (whole-series choices, say) are skipped.

Times: ``start`` and ``end`` are numbers in **seconds from** ``origin_ns`` (the log's start), the
unit of a numeric ``timeColumn`` in seconds, as in our CSV files. They are read as exact decimals
(``1.234567891`` is 1 234 567 891 ns); written as the shortest float text, which is exact to the
ns while a time lies within about a day of the origin; a time that would not come back exactly
is refused (pass an origin nearer the log's start). The export stores ``log_id``, ``annotator`` and
``origin_ns`` in the task's ``data``; an import takes its origin from there unless one is given.

Mapping: accepted segments are the task's annotation; suggestions not yet accepted are its
prediction (Label Studio's pre-annotations), so an import marks them suggested again. A
segment's ``confidence`` is the result's ``score``, its ``note`` the region's ``meta.text[0]``.
Imported segments come back in time order.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from decimal import Decimal
from pathlib import Path
from typing import Any

from ..atomic import write_atomic
from ..log import Segment
from .store import LabelDoc

RESULT_TYPE = "timeserieslabels"
FROM_NAME, TO_NAME = "label", "ts"  # the names in Label Studio's time-series template
MODEL_VERSION = "hrc-replay suggestions"


def _seconds(ns: int, origin_ns: int, where: str) -> float:
    s = (ns - origin_ns) / 1e9
    if origin_ns + int((Decimal(repr(s)) * 1_000_000_000).to_integral_value()) != ns:
        raise ValueError(
            f"{where}: {ns} ns is too far from the origin {origin_ns} ns to be exact in seconds; "
            "pass the log's start as the origin"
        )
    return s


def _result(seg: Segment, i: int, origin_ns: int, where: str, suggested: bool) -> dict[str, Any]:
    item: dict[str, Any] = {
        "id": f"hrc-{i:04d}",
        "from_name": FROM_NAME,
        "to_name": TO_NAME,
        "type": RESULT_TYPE,
        "origin": "prediction" if suggested else "manual",
        "value": {
            "start": _seconds(seg.start_ns, origin_ns, f"{where} {i}"),
            "end": _seconds(seg.end_ns, origin_ns, f"{where} {i}"),
            "instant": False,
            RESULT_TYPE: [seg.label],
        },
    }
    if seg.confidence is not None:
        item["score"] = seg.confidence
    if seg.note:
        item["meta"] = {"text": [seg.note]}
    return item


def to_label_studio(doc: LabelDoc, origin_ns: int = 0, task_id: int = 1) -> list[dict[str, Any]]:
    """One task for ``doc``'s log: its accepted segments as the annotation, its suggestions as
    the prediction (times in seconds from ``origin_ns``)."""
    from .suggest import flags

    where = f"labels of {doc.log_id} by {doc.annotator}: segment"
    pairs = enumerate(zip(doc.segments, flags(doc), strict=True))
    items = [(_result(s, i, origin_ns, where, f), f) for i, (s, f) in pairs]
    done = [r for r, f in items if not f]
    todo = [r for r, f in items if f]
    task: dict[str, Any] = {
        "id": task_id,
        "data": {"log_id": doc.log_id, "annotator": doc.annotator, "origin_ns": origin_ns},
        "annotations": [{"id": 1, "result": done, "was_cancelled": False, "ground_truth": False}]
        if done
        else [],
        "predictions": [{"id": 1, "model_version": MODEL_VERSION, "result": todo}] if todo else [],
    }
    return [task]


def write_label_studio(doc: LabelDoc, path: str | Path, origin_ns: int = 0) -> None:
    """``to_label_studio`` as a JSON file, written atomically."""
    write_atomic(path, json.dumps(to_label_studio(doc, origin_ns), indent=1, sort_keys=True) + "\n")


def _is_number(x: Any) -> bool:
    return isinstance(x, int | float | Decimal) and not isinstance(x, bool) and Decimal(str(x)).is_finite()


def _time(value: dict, key: str, origin_ns: int, where: str) -> int:
    x = value.get(key)
    if not _is_number(x):
        raise ValueError(f"{where}: value.{key} is not a number of seconds: {x!r}")
    # a float (tasks built in Python) is taken as the decimal it prints as
    exact = Decimal(repr(x)) if isinstance(x, float) else Decimal(x)
    return origin_ns + int((exact * 1_000_000_000).to_integral_value())


def _segment(item: Any, origin_ns: int, where: str) -> Segment | None:
    if not isinstance(item, dict):
        raise ValueError(f"{where}: not an object")
    if item.get("type") != RESULT_TYPE:
        return None
    value = item.get("value")
    if not isinstance(value, dict):
        raise ValueError(f"{where}: no value object")
    if value.get("instant"):
        raise ValueError(f"{where}: an instant (a point in time) is not a segment")
    labels = value.get(RESULT_TYPE)
    if not isinstance(labels, list) or len(labels) != 1 or not isinstance(labels[0], str):
        raise ValueError(f"{where}: value.{RESULT_TYPE} must be a list of one label, not {labels!r}")
    score = item.get("score")
    if score is not None and not _is_number(score):
        raise ValueError(f"{where}: score is not a number: {score!r}")
    meta = item.get("meta") or {}
    texts = meta.get("text") if isinstance(meta, dict) else None
    note = texts[0] if isinstance(texts, list) and texts and isinstance(texts[0], str) else ""
    return Segment(
        _time(value, "start", origin_ns, where),
        _time(value, "end", origin_ns, where),
        labels[0],
        "",
        None if score is None else float(score),
        note,
    )


def _list(task: dict, key: str, where: str) -> list:
    x = task.get(key) or []
    if not isinstance(x, list):
        raise ValueError(f"{where}: {key} is not a list")
    return x


def from_label_studio(
    tasks: Any, where: str, log_id: str | None = None, origin_ns: int | None = None
) -> list[tuple[Segment, bool]]:
    """(segment, suggested) pairs from parsed tasks (numbers as ``Decimal``), in time order.

    Tasks whose ``data.log_id`` names another log are skipped; cancelled annotations too.
    ``where`` (the file) starts every error, followed by the task index (from 0) and the place."""
    if not isinstance(tasks, list):
        raise ValueError(f"{where}: expected a list of tasks, found {type(tasks).__name__}")
    out: list[tuple[Segment, bool]] = []
    matched = 0
    for ti, task in enumerate(tasks):
        at = f"{where}: task {ti}"
        if not isinstance(task, dict):
            raise ValueError(f"{at}: not an object")
        data = task.get("data") or {}
        if not isinstance(data, dict):
            raise ValueError(f"{at}: data is not an object")
        if log_id is not None and data.get("log_id") not in (None, log_id):
            continue
        matched += 1
        origin = origin_ns if origin_ns is not None else data.get("origin_ns", 0)
        if isinstance(origin, bool) or not isinstance(origin, int):
            raise ValueError(f"{at}: data.origin_ns is not an integer number of ns: {origin!r}")
        parts: Iterable[tuple[str, bool]] = (("annotations", False), ("predictions", True))
        for key, suggested in parts:
            for ai, ann in enumerate(_list(task, key, at)):
                if not isinstance(ann, dict):
                    raise ValueError(f"{at}, {key}[{ai}]: not an object")
                if ann.get("was_cancelled"):
                    continue
                for ri, item in enumerate(_list(ann, "result", f"{at}, {key}[{ai}]")):
                    seg = _segment(item, origin, f"{at}, {key}[{ai}].result[{ri}]")
                    if seg is not None:
                        out.append((seg, suggested))
    if tasks and not matched:
        raise ValueError(f"{where}: no task is of log {log_id!r}")
    return sorted(out, key=lambda x: (x[0].start_ns, x[0].end_ns))


def read_label_studio(
    path: str | Path, log_id: str | None = None, origin_ns: int | None = None
) -> list[tuple[Segment, bool]]:
    """``from_label_studio`` of a JSON file; a file that is not JSON names the line and column."""
    p = Path(path)
    try:
        tasks = json.loads(p.read_text(encoding="utf-8"), parse_float=Decimal)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{p}: not valid JSON: {exc.msg} at line {exc.lineno}, column {exc.colno}") from None
    return from_label_studio(tasks, str(p), log_id, origin_ns)
