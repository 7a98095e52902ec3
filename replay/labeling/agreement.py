"""Agreement between two annotators: sample-wise Cohen's kappa, per-class agreement, the
confusion matrix between them, and how far apart their matched boundaries lie.

Both annotators' segments are sampled on one clock (``rate_hz``, from ``start_ns``); a
sample no segment covers is labelled ``NONE``, a class of its own, as unlabelled time is
part of what annotators disagree on. Kappa is statsmodels' Cohen's kappa of that
contingency table.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..log import Segment

NONE = "-"


def sample_labels(segments: Sequence[Segment], start_ns: int, end_ns: int, rate_hz: float) -> np.ndarray:
    """The label at each sample time ``start_ns + k / rate_hz`` in ``[start_ns, end_ns)``."""
    step = int(round(1e9 / rate_hz))
    t = np.arange(start_ns, end_ns, step, dtype=np.int64)
    out = np.full(len(t), NONE, dtype=object)
    for s in sorted(segments, key=lambda s: s.start_ns):  # a later segment wins where two overlap
        out[(t >= s.start_ns) & (t < s.end_ns)] = s.label
    return out


def boundaries(segments: Sequence[Segment]) -> np.ndarray:
    return np.array(sorted({b for s in segments for b in (s.start_ns, s.end_ns)}), dtype=np.int64)


@dataclass(frozen=True)
class Agreement:
    kappa: float
    observed: float  # fraction of samples with the same label
    labels: tuple[str, ...]
    confusion: tuple[tuple[int, ...], ...]  # rows: annotator A's label, columns: B's
    per_class: dict  # label -> {"a", "b", "both", "agreement"} in samples; agreement = both / (a + b - both)
    boundary_offset_s: float  # mean distance from each of A's boundaries to B's nearest (NaN if none)
    samples: int

    def report(self) -> str:
        return (
            f"kappa = {self.kappa:.3f}, observed agreement = {self.observed:.3f} over {self.samples} "
            f"samples; mean boundary offset {self.boundary_offset_s:.3f} s"
        )


def agreement(
    a: Sequence[Segment],
    b: Sequence[Segment],
    start_ns: int | None = None,
    end_ns: int | None = None,
    rate_hz: float = 100.0,
) -> Agreement:
    """Compare annotator ``a``'s segments with ``b``'s over ``[start_ns, end_ns)`` (default: the
    span of all segments)."""
    from statsmodels.stats.inter_rater import cohens_kappa

    everything = list(a) + list(b)
    if not everything:
        raise ValueError("neither annotator has any segment")
    start = min(s.start_ns for s in everything) if start_ns is None else start_ns
    end = max(s.end_ns for s in everything) if end_ns is None else end_ns
    la, lb = sample_labels(a, start, end, rate_hz), sample_labels(b, start, end, rate_hz)
    labels = tuple(sorted(set(la) | set(lb)))
    index = {lab: i for i, lab in enumerate(labels)}
    table = np.zeros((len(labels), len(labels)), dtype=np.int64)
    np.add.at(table, ([index[x] for x in la], [index[x] for x in lb]), 1)
    with warnings.catch_warnings():
        # statsmodels also computes kappa's standard error, which divides by zero when a class
        # is used by one annotator only; the kappa itself is well defined then
        warnings.simplefilter("ignore", RuntimeWarning)
        kappa = float(cohens_kappa(table).kappa) if len(labels) > 1 else 1.0
    per_class = {}
    for lab, i in index.items():
        na, nb, both = int(table[i].sum()), int(table[:, i].sum()), int(table[i, i])
        per_class[lab] = {
            "a": na,
            "b": nb,
            "both": both,
            "agreement": both / (na + nb - both) if na + nb else 1.0,
        }
    ba, bb = boundaries(a), boundaries(b)
    offset = (
        float(np.mean([np.min(np.abs(bb - x)) for x in ba]) / 1e9) if len(ba) and len(bb) else float("nan")
    )
    return Agreement(
        kappa,
        float(np.trace(table) / table.sum()),
        labels,
        tuple(map(tuple, table.tolist())),
        per_class,
        offset,
        int(table.sum()),
    )


DISPUTED = "disputed"


def merge(
    a: Sequence[Segment],
    b: Sequence[Segment],
    rule: str = "disputed",
    rate_hz: float = 100.0,
    annotator: str = "consensus",
) -> list[Segment]:
    """A consensus of two annotators, sample by sample: where they agree their label is kept;
    where they disagree ``rule`` decides: ``prefer-a``, ``prefer-b``, or ``disputed`` (the
    label ``disputed``). Runs of one label become segments; unlabelled runs are left out."""
    if rule not in ("prefer-a", "prefer-b", "disputed"):
        raise ValueError(f"rule must be prefer-a, prefer-b or disputed, not {rule!r}")
    everything = list(a) + list(b)
    if not everything:
        return []
    start, end = min(s.start_ns for s in everything), max(s.end_ns for s in everything)
    la, lb = sample_labels(a, start, end, rate_hz), sample_labels(b, start, end, rate_hz)
    if rule == "disputed":
        # one side unlabelled is no dispute: the other side's label is taken
        pick = np.where(la == NONE, lb, np.where(lb == NONE, la, DISPUTED))
    else:
        first, second = (la, lb) if rule == "prefer-a" else (lb, la)
        pick = np.where(first == NONE, second, first)
    out = np.where(la == lb, la, pick)
    step = int(round(1e9 / rate_hz))
    segments, i = [], 0
    while i < len(out):
        j = i
        while j + 1 < len(out) and out[j + 1] == out[i]:
            j += 1
        if out[i] != NONE:
            segments.append(
                Segment(start + i * step, min(start + (j + 1) * step, end), str(out[i]), annotator)
            )
        i = j + 1
    return segments
