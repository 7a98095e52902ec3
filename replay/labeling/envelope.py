"""Min/max envelopes of a stream over a time window, for drawing long logs quickly.

The window ``[t0_ns, t1_ns)`` is cut into ``n`` buckets of equal log time (the edges are
exact integers: bucket ``i`` starts at ``t0 + (t1 - t0) * i // n``); each bucket keeps the
smallest and largest value of every column among its samples, so a plot one bucket per
pixel wide looks like the full signal (peaks are never lost). A window holding fewer
samples than ``n`` is returned at full resolution instead: the samples themselves.
NaN samples are ignored within a bucket; a bucket without samples (or only NaN) is NaN,
which the page draws as a gap.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

#: the most buckets one request may ask for (a very wide screen is ~8000 px)
MAX_BUCKETS = 100_000


@dataclass(frozen=True)
class Envelope:
    """One stream's view of a window.

    ``full``: ``t_ns`` (K,) int64 are the sample times and ``lo == hi`` their (K, C) values.
    Buckets: ``t_ns`` (n,) int64 are the buckets' start times (each ``bucket_ns`` or one ns
    more wide; the last ends at ``t1``), ``lo`` / ``hi`` (n, C) the minimum and maximum.
    ``count`` is the number of samples in the window. Values keep the stream's units.
    """

    t_ns: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    full: bool
    bucket_ns: int
    count: int


def bucket_edges(t0_ns: int, t1_ns: int, n: int) -> np.ndarray:
    """(n + 1,) int64 edges ``t0 + span * i // n``, computed without overflow."""
    span = t1_ns - t0_ns
    q, r = divmod(span, n)
    i = np.arange(n + 1, dtype=np.int64)
    return t0_ns + q * i + (r * i) // n


def envelope(
    t_ns: np.ndarray,
    values: np.ndarray,
    t0_ns: int,
    t1_ns: int,
    n: int,
    columns: Sequence[int] | None = None,
) -> Envelope:
    """The min/max envelope of ``values`` (N, C) stamped ``t_ns`` (N,) over ``[t0_ns, t1_ns)``.

    ``t_ns`` must be sorted (streams are). At most ``n`` buckets; full resolution when the
    window holds fewer than ``n`` samples. ``columns`` picks columns by index (default: all)
    without copying the others.
    """
    t0_ns, t1_ns, n = int(t0_ns), int(t1_ns), int(n)
    if t1_ns <= t0_ns:
        raise ValueError(f"the window must end after it starts (t0 {t0_ns} ns, t1 {t1_ns} ns)")
    if not 1 <= n <= MAX_BUCKETS:
        raise ValueError(f"n must be between 1 and {MAX_BUCKETS} buckets, not {n}")
    values = np.asarray(values, dtype=np.float64)
    if values.ndim == 1:
        values = values.reshape(-1, 1)
    cols = list(range(values.shape[1])) if columns is None else [int(c) for c in columns]
    i0, i1 = (int(i) for i in np.searchsorted(t_ns, [t0_ns, t1_ns], side="left"))
    count = i1 - i0
    if count < n:
        v = values[i0:i1, cols]
        return Envelope(np.asarray(t_ns[i0:i1], dtype=np.int64), v, v, True, 0, count)
    edges = bucket_edges(t0_ns, t1_ns, n)
    idx = np.searchsorted(t_ns, edges, side="left")
    counts = np.diff(idx)
    lo = np.full((n, len(cols)), np.nan)
    hi = np.full((n, len(cols)), np.nan)
    filled = counts > 0
    starts = idx[:-1][filled]
    # reduceat over the window only: empty buckets hold no samples, so the stretch between two
    # consecutive non-empty starts is exactly one bucket; fmin/fmax skip NaN samples. One
    # (strided, uncopied) column at a time: as fast as all at once, and only the columns asked for
    window = values[: idx[-1]]
    with np.errstate(invalid="ignore"):
        for k, j in enumerate(cols):
            lo[filled, k] = np.fmin.reduceat(window[:, j], starts)
            hi[filled, k] = np.fmax.reduceat(window[:, j], starts)
    return Envelope(edges[:-1], lo, hi, False, (t1_ns - t0_ns) // n, count)
