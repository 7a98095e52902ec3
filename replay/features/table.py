"""Labelled feature tables: haptic features of a log per tick, per window or per label segment.

A table has one row per unit (a control tick, a window of ``window_s``, or a label segment):
``log_id, participant, trial, condition, start_ns, end_ns, label`` and then the 30 features.
Labels come from the log's segments (or the ones given): a tick takes the label of the
segment that holds it, a window the label most of its ticks have (ties: the first in
``PATTERNS`` order, then by name), and ticks outside every segment get an empty label.
Windows are consecutive, not overlapping, and start at the first tick with features.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from ..log import Log, Segment
from .haptic import FEATURE_NAMES, HapticFeatureExtractor

PATTERNS = ("WH", "CD", "CP")
ID_COLUMNS = ("log_id", "participant", "trial", "condition", "start_ns", "end_ns", "label")
WRENCHES = ("human/wrench", "robot/wrench")


def tick_features(log: Log, rate_hz: float = 125.0, **extractor: float) -> tuple[np.ndarray, np.ndarray]:
    """Control ticks (int64 ns) from the first wrench sample to the log's end, and their (T, 30)
    features from the zero-order-held wrenches (as the engine would hand them to a pipeline)."""
    from ..engine import observe_block, tick_ns

    missing = [n for n in WRENCHES if n not in log or not len(log[n])]
    if missing:
        where = log.metadata.get("log_id", "the log")
        raise ValueError(f"{where}: no {' or '.join(missing)} stream, so no haptic features")
    start = min(int(log[n].t_ns[0]) for n in WRENCHES)
    ticks = np.arange(start, log.end_ns + 1, tick_ns(rate_hz), dtype=np.int64)
    block = observe_block(log, WRENCHES, ticks)
    ext = HapticFeatureExtractor(rate_hz=rate_hz, **extractor)
    return ticks, ext.transform(block.values["human/wrench"], block.values["robot/wrench"])


def tick_labels(ticks: np.ndarray, segments: Sequence[Segment]) -> np.ndarray:
    """The label of the segment ``[start, end)`` holding each tick ('' where none does)."""
    out = np.full(len(ticks), "", dtype=object)
    for s in sorted(segments, key=lambda s: s.start_ns):
        lo, hi = np.searchsorted(ticks, [s.start_ns, s.end_ns], side="left")
        out[lo:hi] = s.label
    return out


def _majority(labels: np.ndarray) -> str:
    names, counts = np.unique(labels.astype(str), return_counts=True)
    order = {p: i for i, p in enumerate(PATTERNS)}
    best = max(zip(counts, names, strict=True), key=lambda c: (c[0], -order.get(c[1], 99), c[1] == ""))
    return str(best[1])


def feature_table(
    log: Log,
    rate_hz: float = 125.0,
    per: str = "window",
    window_s: float = 0.16,
    segments: Sequence[Segment] | None = None,
    **extractor: float,
) -> pd.DataFrame:
    """The log's haptic features per ``tick``, ``window`` (means) or ``segment`` (means).

    ``segments`` default to the log's own; pass a label store's to use an annotator's labels.
    """
    if per not in ("tick", "window", "segment"):
        raise ValueError(f"per must be tick, window or segment, not {per!r}")
    ticks, feats = tick_features(log, rate_hz, **extractor)
    segs = list(log.segments if segments is None else segments)
    labels = tick_labels(ticks, segs)
    ok = np.isfinite(feats).all(axis=1)
    ticks, feats, labels = ticks[ok], feats[ok], labels[ok]
    dt = int(round(1e9 / rate_hz))
    if per == "tick":
        start, end, lab, val = ticks, ticks + dt, labels, feats
    elif per == "window":
        n = max(1, int(round(window_s * rate_hz)))
        k = len(ticks) // n  # a trailing partial window is dropped
        start = ticks[: k * n : n]
        end = start + n * dt
        lab = np.array([_majority(labels[i * n : (i + 1) * n]) for i in range(k)], dtype=object)
        val = feats[: k * n].reshape(k, n, -1).mean(axis=1)
    else:
        rows = [
            (s.start_ns, s.end_ns, s.label, feats[m].mean(axis=0))
            for s in sorted(segs, key=lambda s: s.start_ns)
            if (m := (ticks >= s.start_ns) & (ticks < s.end_ns)).any()
        ]
        start = np.array([r[0] for r in rows], dtype=np.int64)
        end = np.array([r[1] for r in rows], dtype=np.int64)
        lab = np.array([r[2] for r in rows], dtype=object)
        val = np.array([r[3] for r in rows]).reshape(len(rows), len(FEATURE_NAMES))
    meta = log.metadata
    df = pd.DataFrame(
        {
            "log_id": str(meta.get("log_id", "")),
            "participant": str(meta.get("participant", "")),
            "trial": str(meta.get("trial", "")),
            "condition": str(meta.get("condition", "")),
            "start_ns": np.asarray(start, dtype=np.int64),
            "end_ns": np.asarray(end, dtype=np.int64),
            "label": np.asarray(lab, dtype=object).astype(str),
        }
    )
    return pd.concat([df, pd.DataFrame(val, columns=list(FEATURE_NAMES))], axis=1)


__all__ = ["ID_COLUMNS", "PATTERNS", "feature_table", "tick_features", "tick_labels"]
