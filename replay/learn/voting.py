"""A voting buffer: the majority of the last N predictions, on top of any classifier.

A classifier that decides at every control tick flickers where the classes meet; the study
smooths its output with the majority of the last ``n`` raw predictions. Ties (two labels
equally often in the window) go to the label seen most recently among the tied ones, so a
change of pattern is taken up as soon as it is no longer outvoted.

``VotingBuffer`` is the causal, one-step-at-a-time form for the closed loop (pure Python, a
few microseconds a step); ``vote_block`` is the vectorised form for a whole sequence. They give
the same answers (tested): ``vote_block(seq, n)[t] == buffer.push(seq[t])`` after ``reset()``.
Labels are any integers (e.g. indices into PATTERNS, or -1 for "none").
"""

from __future__ import annotations

from collections import deque

import numpy as np


class VotingBuffer:
    """Majority of the last ``n`` pushed labels (the current one included)."""

    def __init__(self, n: int = 5) -> None:
        if int(n) < 1:
            raise ValueError(f"VotingBuffer needs n >= 1, not {n}")
        self.n = int(n)
        self._window: deque[int] = deque()
        self._counts: dict[int, int] = {}

    def reset(self) -> None:
        self._window.clear()
        self._counts.clear()

    def push(self, label_index: int) -> int:
        """Add one raw prediction; return the voted label."""
        label = int(label_index)
        win, counts = self._window, self._counts
        win.append(label)
        counts[label] = counts.get(label, 0) + 1
        if len(win) > self.n:
            old = win.popleft()
            left = counts[old] - 1
            if left:
                counts[old] = left
            else:
                del counts[old]
        best = max(counts.values())
        if counts[label] == best:  # the newest label wins every tie it is part of
            return label
        for x in reversed(win):  # else the most recent of the tied labels
            if counts[x] == best:
                return x
        raise AssertionError("unreachable")  # pragma: no cover

    def __len__(self) -> int:
        return len(self._window)


def vote_block(indices, n: int = 5) -> np.ndarray:
    """The voted label at every step of ``indices`` (T,), as ``VotingBuffer(n)`` would give."""
    if int(n) < 1:
        raise ValueError(f"vote_block needs n >= 1, not {n}")
    n = int(n)
    seq = np.asarray(indices).astype(np.int64, copy=False).reshape(-1)
    t_len = len(seq)
    if t_len == 0:
        return seq.copy()
    labels = np.unique(seq)
    pos = np.arange(t_len)
    score = np.empty((len(labels), t_len), dtype=np.int64)
    for k, lab in enumerate(labels):
        hit = seq == lab
        c = np.cumsum(hit)
        count = c.copy()
        count[n:] -= c[:-n]  # occurrences within the window [t-n+1, t]
        last = np.maximum.accumulate(np.where(hit, pos, -1))  # latest occurrence at or before t
        # the count decides; among equal counts the later last occurrence (0 <= last < T) wins
        score[k] = count * (t_len + 1) + last
    return labels[np.argmax(score, axis=0)]
