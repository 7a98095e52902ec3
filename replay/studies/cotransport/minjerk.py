"""Minimum-jerk movements re-planned from the current state (Hoff & Arbib 1993).

A movement from the state (position p0, velocity v0, acceleration a0) to rest at the goal pf
(zero velocity and acceleration) in D seconds that minimises the integrated squared jerk is the
quintic ``p(s) = c0 + c1 s + ... + c5 s^5`` of the time s since the plan (Flash & Hogan 1985 for
a start at rest; Hoff & Arbib 1993 for a start in motion, the form used here). Re-planning it
from the state the movement is in, with the time left, is Hoff & Arbib's model of how a person
corrects a reach for a moved target or a perturbed hand: the new plan starts where the hand is
and as fast as it goes, so the correction is smooth.

Every quantity is per axis (numpy arrays broadcast); units are the caller's (m or rad, s).
"""

from __future__ import annotations

import numpy as np


def quintic(p0: np.ndarray, v0: np.ndarray, a0: np.ndarray, pf: np.ndarray, dur_s: float) -> np.ndarray:
    """The coefficients (6, axes) c0..c5 of the minimum-jerk movement from (p0, v0, a0) to rest
    at ``pf`` in ``dur_s`` seconds (> 0)."""
    p0, v0, a0, pf = (np.asarray(v, dtype=np.float64) for v in (p0, v0, a0, pf))
    d = float(dur_s)
    h = pf - p0
    c3 = (20.0 * h - 12.0 * v0 * d - 3.0 * a0 * d * d) / (2.0 * d**3)
    c4 = (-30.0 * h + 16.0 * v0 * d + 3.0 * a0 * d * d) / (2.0 * d**4)
    c5 = (12.0 * h - 6.0 * v0 * d - a0 * d * d) / (2.0 * d**5)
    return np.stack([p0, v0, 0.5 * a0, c3, c4, c5])


def evaluate(coef: np.ndarray, dur_s: float, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position, velocity and acceleration of a plan ``s`` seconds after it was made; before 0 the
    start, after ``dur_s`` at rest at its goal."""
    s = min(max(s, 0.0), dur_s)
    c0, c1, c2, c3, c4, c5 = coef
    p = c0 + s * (c1 + s * (c2 + s * (c3 + s * (c4 + s * c5))))
    v = c1 + s * (2.0 * c2 + s * (3.0 * c3 + s * (4.0 * c4 + s * 5.0 * c5)))
    a = 2.0 * c2 + s * (6.0 * c3 + s * (12.0 * c4 + s * 20.0 * c5))
    if s >= dur_s:
        v, a = np.zeros_like(v), np.zeros_like(a)
    return p, v, a
