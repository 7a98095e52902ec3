"""Labels from the label store as an MCAP channel, ``/hrc_replay/labels``, and back.

One JSON message per segment (``json`` encoding, a ``jsonschema`` schema, as Foxglove reads
them), at the segment's start time (log time, ns; a negative start is stamped 0), carrying
``annotator, label, start_ns, end_ns, confidence, note, suggested`` and the label document's
``version`` and ``label_set``. Annotators come in name order, each one's segments in the
document's order. Reading gives the segments in ``Log.segments`` after those of the log itself
(``/hrc_replay/log``); ``read_label_docs`` gives the documents with their suggested flags.

``write_mcap_with_labels`` drops the log's own segments of every annotator it writes from the
store, so that the store's version replaces them and converting a file twice does not repeat
them. An annotator with no segments leaves no trace in the channel.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..log import Log, Segment
from ..readers.label_topic import LABEL_TOPIC, LabelMessages
from .store import LabelDoc

__all__ = [
    "LABEL_TOPIC",
    "SCHEMA",
    "docs_from",
    "label_messages",
    "read_label_docs",
    "write_mcap_with_labels",
]
SCHEMA_NAME = "hrc_replay.LabelSegment"
SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": SCHEMA_NAME,
    "description": "One labelled interval [start_ns, end_ns) of a log, by one annotator (log time, ns).",
    "type": "object",
    "properties": {
        "annotator": {"type": "string"},
        "label": {"type": "string"},
        "start_ns": {"type": "integer", "description": "start, log time in ns (inclusive)"},
        "end_ns": {"type": "integer", "description": "end, log time in ns (exclusive)"},
        "confidence": {"type": ["number", "null"]},
        "note": {"type": "string"},
        "suggested": {"type": "boolean", "description": "a suggestion nobody has accepted yet"},
        "version": {"type": "integer", "description": "the label document's version in the store"},
        "label_set": {"type": "string"},
    },
    "required": ["annotator", "label", "start_ns", "end_ns", "suggested"],
}


def label_messages(docs: Sequence[LabelDoc]) -> list[tuple[int, dict[str, Any]]]:
    """(log time in ns, message) for every segment of ``docs``, annotators in name order."""
    from .suggest import flags

    out = []
    for doc in sorted(docs, key=lambda d: d.annotator):
        for s, f in zip(doc.segments, flags(doc), strict=True):
            msg = {**s.to_json(), "annotator": doc.annotator, "suggested": f}
            msg.update(version=doc.version, label_set=doc.label_set)
            out.append((max(int(s.start_ns), 0), msg))
    return out


def write_mcap_with_labels(log: Log, path: str | Path, docs: Sequence[LabelDoc]) -> None:
    """``write_mcap`` of ``log`` plus the ``/hrc_replay/labels`` channel of ``docs``."""
    from ..readers.writers import McapWriter

    written = {d.annotator for d in docs}
    own = tuple(s for s in log.segments if s.annotator not in written)
    with McapWriter(path, log.events, own, log.metadata) as w:
        w.write(log.streams.values())
        w.write_json(LABEL_TOPIC, SCHEMA_NAME, SCHEMA, label_messages(docs))


def docs_from(labels: LabelMessages, log_id: str) -> list[LabelDoc]:
    """The label documents of the messages a reader collected, one per annotator (name order)."""
    by: dict[str, list[tuple[Segment, bool, dict]]] = {}
    for m in labels.messages:
        by.setdefault(m[0].annotator, []).append(m)
    return [
        LabelDoc(
            log_id,
            name,
            tuple(s for s, _, _ in ms),
            int(ms[0][2].get("version", 0)),
            str(ms[0][2].get("label_set", "")),
            "from " + LABEL_TOPIC,
            tuple(f for _, f, _ in ms),
        )
        for name, ms in sorted(by.items())
    ]


def read_label_docs(path: str | Path) -> list[LabelDoc]:
    """The label documents an MCAP file's ``/hrc_replay/labels`` channel holds (suggested flags
    included), one per annotator; ``log_id`` from the file's metadata."""
    from ..readers import open_raw
    from ..readers.assemble import META_TOPIC, Assembler

    raw = open_raw(path)
    asm = Assembler(raw)
    for batch in raw.batches:
        if raw.connections[batch.conn].topic in (LABEL_TOPIC, META_TOPIC):
            asm.add(batch)
    log = asm.finish()
    return docs_from(asm.labels, str(log.metadata.get("log_id", "")))


__all__ = [
    "LABEL_TOPIC",
    "SCHEMA",
    "docs_from",
    "label_messages",
    "read_label_docs",
    "write_mcap_with_labels",
]
