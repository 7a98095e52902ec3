"""Rerun views of labels: each annotator on its own entity, and where two annotators disagree.

``labels_to_rrd`` writes the log's recording (``replay.viz.log_to_rrd``) with the store's label
documents in place of the log's segments by the same annotators, and adds:

- ``labels/<annotator>`` and ``labels/<annotator>/active`` as ``viz`` draws any segments (a
  ``TextLog`` of starts and ends, a ``Scalars`` step of the active label's index);
- ``labels/<annotator>/suggested``: ``TextLog``, ``"<label> suggested"`` at the start of each
  suggestion nobody has accepted yet;
- ``labels/disagreement``: ``TextLog`` ``"<a>: <label> / <b>: <label>"`` at the start of each
  interval where the two annotators' sample-wise labels differ (``agreement.sample_labels`` at
  ``rate_hz``, unlabelled time is the class ``-``), ``"agree"`` at its end; and
  ``labels/disagreement/active``: ``Scalars`` 1 inside such an interval, 0 outside, as a step.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import rerun as rr

from ..log import Log, Segment
from .agreement import sample_labels
from .store import LabelDoc

DISAGREEMENT = "labels/disagreement"


@dataclass(frozen=True)
class Disagreement:
    """``[start_ns, end_ns)`` (log time, ns) where annotator a said ``label_a`` and b ``label_b``."""

    start_ns: int
    end_ns: int
    label_a: str
    label_b: str


def disagreements(
    a: Sequence[Segment], b: Sequence[Segment], start_ns: int, end_ns: int, rate_hz: float = 100.0
) -> list[Disagreement]:
    """The intervals where ``a``'s and ``b``'s labels differ, sampled at ``rate_hz`` over
    ``[start_ns, end_ns)``; a sample stands for the ``1 / rate_hz`` s that follow it."""
    la, lb = sample_labels(a, start_ns, end_ns, rate_hz), sample_labels(b, start_ns, end_ns, rate_hz)
    step = int(round(1e9 / rate_hz))
    out: list[Disagreement] = []
    i = 0
    while i < len(la):
        j = i
        while j + 1 < len(la) and la[j + 1] == la[i] and lb[j + 1] == lb[i]:
            j += 1
        if la[i] != lb[i]:
            t0, t1 = start_ns + i * step, min(start_ns + (j + 1) * step, end_ns)
            out.append(Disagreement(t0, t1, str(la[i]), str(lb[i])))
        i = j + 1
    return out


def send_disagreement(
    rec: rr.RecordingStream, names: tuple[str, str], spans: Sequence[Disagreement], start_ns: int, end_ns: int
) -> None:
    """The ``labels/disagreement`` entities (module doc) of one pair of annotators."""
    from ..viz import send_text, time_index

    a, b = names
    texts = [t for d in spans for t in (f"{a}: {d.label_a} / {b}: {d.label_b}", "agree")]
    send_text(rec, DISAGREEMENT, [t for d in spans for t in (d.start_ns, d.end_ns)], texts)
    change = {start_ns: 0.0}
    for d in spans:  # an end drops to 0 unless the next disagreement starts there
        change.setdefault(d.end_ns, 0.0)
        change[d.start_ns] = 1.0
    change.setdefault(end_ns, 0.0)
    t = np.array(sorted(change), dtype=np.int64)
    v = np.array([change[k] for k in t])
    # a step: hold each value until 1 ns before the next change
    t, v = np.concatenate([t, t[1:] - 1]), np.concatenate([v, v[:-1]])
    order = np.argsort(t, kind="stable")
    path = f"{DISAGREEMENT}/active"
    rec.log(path, rr.SeriesLines(names=f"{a} and {b} disagree (1) or agree (0)"), static=True)
    rec.send_columns(path, time_index(t[order]), rr.Scalars.columns(scalars=v[order]), strict=True)


def send_suggested(rec: rr.RecordingStream, doc: LabelDoc) -> None:
    """``labels/<annotator>/suggested`` for the suggestions in ``doc`` not yet accepted."""
    from ..viz import entity_path, send_text
    from .suggest import flags

    segs = [s for s, f in zip(doc.segments, flags(doc), strict=True) if f]
    path = entity_path("labels", doc.annotator) + "/suggested"
    send_text(rec, path, [s.start_ns for s in segs], [f"{s.label} suggested" for s in segs])


def labels_to_rrd(
    log: Log,
    docs: Sequence[LabelDoc],
    path: str | Path,
    pair: tuple[str, str] | None = None,
    rate_hz: float = 100.0,
) -> Path:
    """The log's recording with ``docs``' labels and the disagreement of ``pair`` (default: the
    first two of ``docs``' annotators in name order; none with fewer than two)."""
    from ..viz import log_to_rrd

    names = sorted(d.annotator for d in docs)
    if "disagreement" in names:
        raise ValueError("an annotator named 'disagreement' would hide the disagreement view")
    own = [s for s in log.segments if s.annotator not in names]
    segs = own + [replace(s, annotator=d.annotator) for d in docs for s in d.segments]
    if pair is None and len(names) >= 2:
        pair = (names[0], names[1])
    everyone = {s.annotator for s in segs}
    for name in pair or ():
        if name not in everyone:
            raise ValueError(f"no labels by {name!r} to compare (annotators: {', '.join(sorted(everyone))})")
    span = [log.start_ns, log.end_ns]
    if span[0] is None and segs:
        span = [min(s.start_ns for s in segs), max(s.end_ns for s in segs)]

    def extra(rec: rr.RecordingStream) -> None:
        for d in docs:
            send_suggested(rec, d)
        if pair is not None and span[0] is not None:
            by = [[s for s in segs if s.annotator == n] for n in pair]
            spans = disagreements(by[0], by[1], span[0], span[1], rate_hz)
            send_disagreement(rec, pair, spans, span[0], span[1])

    return log_to_rrd(log.replace(segments=tuple(segs)), path, extra=extra)
