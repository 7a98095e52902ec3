"""Suggested labels: pre-labels a person accepts or corrects, kept in the store as suggestions.

Three sources, each giving a list of ``Segment`` (times int64 ns, log time):

- ``from_log_segments``: a log's own segments, e.g. the ``ground-truth`` of a synthesised log.
- ``from_index_stream``: a run's stream of class indices (``debug/pattern``: 0, 1, 2 into the
  class names; -1 or NaN for none). A run of equal indices from tick ``i`` to tick ``j`` becomes
  ``[t_i, t_(j+1))``; the last run ends one median tick period after its last tick (clipped to
  ``end_ns``). Runs shorter than ``min_s`` seconds are dropped, not merged into a neighbour:
  the gap they leave is for the person to fill.
- ``from_changepoints``: change points (``ruptures``, PELT or binary segmentation) in chosen
  stream columns, resampled onto one clock of ``rate_hz`` (linear interpolation) and
  standardised per column (zero mean, unit variance) so that newtons and metres weigh alike.
  The default penalty is ``3 * d * ln(n)`` for ``d`` columns and ``n`` samples (BIC-like for a
  mean shift in unit-variance data). Segments between change points are labelled by a declared
  rule: the labels given are cycled in order (one label: all segments get it). Only the
  boundaries are a suggestion; a person decides the labels. PELT with the ``l2`` or ``rbf`` cost
  runs as ruptures' compiled ``KernelCPD`` (linear or rbf kernel: the same cost, the same
  change points), as the pure-Python ``Pelt`` takes seconds for a few hundred samples.

``add_suggestions`` puts suggestions into an annotator's ``LabelDoc``: earlier suggestions not
yet accepted are replaced, accepted (or hand-made) segments are kept, and a suggestion is cut
where it would overlap one of them. ``accept`` clears the flags; saving either makes a new version.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..log import Log, Segment, Stream
from .store import LabelDoc

SOURCES = ("ground-truth", "run", "changepoints")
_KERNELS = {"l2": "linear", "rbf": "rbf"}  # ruptures cost model -> the kernel of the same cost
ANY_ANNOTATOR = "*"


def flags(doc: LabelDoc) -> tuple[bool, ...]:
    """One suggested-flag per segment (a file written before suggestions existed has none: False)."""
    f = tuple(bool(x) for x in doc.suggested)
    return (f + (False,) * len(doc.segments))[: len(doc.segments)]


def from_log_segments(log: Log, annotator: str = "ground-truth", as_annotator: str = "") -> list[Segment]:
    """The log's segments by ``annotator`` (``"*"``: every annotator), renamed to ``as_annotator``."""
    segs = [s for s in log.segments if annotator == ANY_ANNOTATOR or s.annotator == annotator]
    if not segs:
        have = sorted({s.annotator for s in log.segments})
        raise ValueError(
            f"the log has no segments by {annotator!r} (its annotators: {', '.join(have) or 'none'})"
        )
    return sorted((replace(s, annotator=as_annotator) for s in segs), key=lambda s: (s.start_ns, s.end_ns))


def from_index_stream(
    stream: Stream,
    classes: Sequence[str],
    column: str | None = None,
    min_s: float = 0.0,
    end_ns: int | None = None,
    annotator: str = "",
) -> list[Segment]:
    """Segments from runs of equal class index in one column of ``stream`` (see the module doc)."""
    if column is None:
        if len(stream.columns) != 1:
            raise ValueError(
                f"stream {stream.name!r} has {len(stream.columns)} columns ({', '.join(stream.columns)}); "
                "name one"
            )
        column = stream.columns[0]
    if column not in stream.columns:
        raise ValueError(f"stream {stream.name!r} has no column {column!r} ({', '.join(stream.columns)})")
    if not len(stream):
        return []
    v, t = stream.column(column), stream.t_ns
    idx = np.where(np.isfinite(v), v, -1.0)
    bad = np.flatnonzero((idx != np.round(idx)) | (idx >= len(classes)) | (idx < -1))
    if bad.size:
        i = int(bad[0])
        raise ValueError(
            f"stream {stream.name!r}, sample {i} (t = {int(t[i])} ns): {v[i]!r} is not an index into "
            f"the {len(classes)} classes {', '.join(classes)} (or -1 for none)"
        )
    idx = idx.astype(np.int64)
    period = int(np.median(np.diff(t))) if len(t) > 1 else 0
    ends = np.append(t[1:], t[-1] + period)
    if end_ns is not None:
        ends = np.minimum(ends, end_ns)
    starts_at = np.flatnonzero(np.diff(idx, prepend=idx[0] - 1))  # first tick of each run
    out = []
    for a, b in zip(starts_at, np.append(starts_at[1:], len(idx)), strict=True):
        k, s, e = int(idx[a]), int(t[a]), int(ends[b - 1])
        if k >= 0 and e > s and (e - s) >= min_s * 1e9:
            out.append(Segment(s, e, classes[k], annotator))
    return out


def run_stream(
    run_dir: str | Path, stream: str = "debug/pattern", log_path: str | Path | None = None, log_id: str = ""
) -> Stream:
    """One output stream of a saved run (``replay.run.load_run``); with ``log_id``, the run must
    be of that log (its manifest's ``log_id``)."""
    from ..run import load_run

    d = Path(run_dir)
    if not (d / "manifest.json").is_file():
        raise ValueError(f"{d}: not a run directory (no manifest.json)")
    ran_on = str(json.loads((d / "manifest.json").read_text(encoding="utf-8")).get("log_id", ""))
    if log_id and ran_on and ran_on != log_id:
        raise ValueError(f"{d}: the run replayed log {ran_on!r}, not {log_id!r}")
    outputs = load_run(d, log_path).outputs
    if stream not in outputs:
        raise ValueError(f"{d}: the run has no stream {stream!r} (its streams: {', '.join(outputs.streams)})")
    return outputs[stream]


def _select(log: Log, selectors: Sequence[str]) -> list[tuple[Stream, str]]:
    """``stream`` (all its columns) or ``stream:column`` -> (stream, column) pairs."""
    out = []
    for sel in selectors:
        name, _, col = sel.partition(":")
        if name not in log:
            raise ValueError(f"no stream {name!r} in the log (streams: {', '.join(log.streams)})")
        s = log[name]
        if col and col not in s.columns:
            raise ValueError(f"stream {name!r} has no column {col!r} ({', '.join(s.columns)})")
        out += [(s, c) for c in ([col] if col else s.columns)]
    if not out:
        raise ValueError("name at least one stream (or stream:column) to find change points in")
    return out


def from_changepoints(
    log: Log,
    selectors: Sequence[str],
    labels: Sequence[str],
    method: str = "pelt",
    model: str = "l2",
    rate_hz: float = 20.0,
    penalty: float | None = None,
    n_bkps: int | None = None,
    min_s: float = 0.5,
    annotator: str = "",
) -> list[Segment]:
    """Segments between change points of the selected columns over the whole log (module doc).

    ``method`` is ``pelt`` or ``binseg``; ``n_bkps`` (binseg only) asks for that many change
    points instead of a penalty; ``min_s`` is the shortest segment (s)."""
    import ruptures as rpt

    if method not in ("pelt", "binseg"):
        raise ValueError(f"method must be pelt or binseg, not {method!r}")
    if n_bkps is not None and method != "binseg":
        raise ValueError("a number of change points needs --method binseg (PELT takes a penalty)")
    if not labels:
        raise ValueError("give at least one label for the segments between change points")
    if rate_hz <= 0:
        raise ValueError("the resampling rate must be positive")
    cols = _select(log, selectors)
    start, end = log.start_ns, log.end_ns
    if start is None or end <= start:
        raise ValueError("the log is empty: no change points to find")
    step = int(round(1e9 / rate_hz))
    grid = np.arange(start, end, step, dtype=np.int64)
    signal = np.empty((len(grid), len(cols)))
    for j, (s, c) in enumerate(cols):
        v, ok = s.column(c), np.isfinite(s.column(c))
        if ok.sum() < 2:
            raise ValueError(f"{s.name}:{c} has fewer than two finite samples")
        signal[:, j] = np.interp(grid, s.t_ns[ok], v[ok])
    sd = signal.std(axis=0)
    signal = (signal - signal.mean(axis=0)) / np.where(sd > 0, sd, 1.0)
    min_size = max(2, math.ceil(min_s * rate_hz))
    if method == "pelt" and model in _KERNELS:
        # ruptures' kernel PELT is compiled: the same change points as Pelt(model=...), ~1000x faster
        algo = rpt.KernelCPD(kernel=_KERNELS[model], min_size=min_size, jump=1)
    else:
        algo = (rpt.Pelt if method == "pelt" else rpt.Binseg)(model=model, min_size=min_size, jump=1)
    algo.fit(signal)
    if n_bkps is not None:
        bkps = algo.predict(n_bkps=n_bkps)
    else:
        pen = 3.0 * len(cols) * math.log(len(grid)) if penalty is None else penalty
        bkps = algo.predict(pen=pen)
    bounds = [start] + [int(grid[int(b)]) for b in bkps[:-1]] + [end]  # the last breakpoint is n
    return [
        Segment(a, b, labels[i % len(labels)], annotator)
        for i, (a, b) in enumerate(zip(bounds, bounds[1:], strict=False))
        if b > a
    ]


def _minus(seg: Segment, taken: Sequence[Segment]) -> list[Segment]:
    """The parts of ``seg`` that no segment of ``taken`` covers."""
    parts = [seg]
    for t in taken:
        nxt = []
        for p in parts:
            if t.end_ns <= p.start_ns or t.start_ns >= p.end_ns:
                nxt.append(p)
                continue
            if p.start_ns < t.start_ns:
                nxt.append(replace(p, end_ns=t.start_ns))
            if t.end_ns < p.end_ns:
                nxt.append(replace(p, start_ns=t.end_ns))
        parts = nxt
    return parts


def add_suggestions(doc: LabelDoc, suggestions: Sequence[Segment], label_set: str = "") -> LabelDoc:
    """``doc`` with its unaccepted suggestions replaced by ``suggestions`` (annotator set to the
    doc's). Accepted segments stay; suggestions are cut where they would overlap them. The
    segments come in time order. Not saved: pass the result to ``LabelStore.save``."""
    kept = [s for s, f in zip(doc.segments, flags(doc), strict=True) if not f]
    new = [p for s in suggestions for p in _minus(replace(s, annotator=doc.annotator), kept)]
    both = sorted([(s, False) for s in kept] + [(s, True) for s in new], key=lambda x: x[0].start_ns)
    return replace(
        doc,
        segments=tuple(s for s, _ in both),
        suggested=tuple(f for _, f in both),
        label_set=label_set or doc.label_set,
    )


def accept(doc: LabelDoc, indices: Sequence[int] | None = None) -> LabelDoc:
    """``doc`` with the suggestions at ``indices`` (default: all) accepted. An index that is out
    of range or not a suggestion is an error."""
    f = list(flags(doc))
    for i in range(len(f)) if indices is None else indices:
        if not 0 <= i < len(f):
            raise ValueError(f"labels of {doc.log_id} by {doc.annotator}: no segment {i} ({len(f)} segments)")
        if indices is not None and not f[i]:
            raise ValueError(f"labels of {doc.log_id} by {doc.annotator}: segment {i} is not a suggestion")
        f[i] = False
    return replace(doc, suggested=tuple(f))
