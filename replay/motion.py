"""Human motion primitives the scenarios' synthetic people share.

A reach follows the minimum-jerk profile of Flash & Hogan (1985): position along the straight line
from start to goal is s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ of the normalised time τ, with a lateral bow (a
half sine, ``curvature`` m at its widest) as real reaches curve. Positions in m, world frame.
"""

from __future__ import annotations

import numpy as np


def min_jerk(tau: np.ndarray) -> np.ndarray:
    """Minimum-jerk profile s(τ) = 10τ³ − 15τ⁴ + 6τ⁵, clamped to [0, 1]."""
    t = np.clip(tau, 0.0, 1.0)
    return t**3 * (10 - 15 * t + 6 * t**2)


def reach_path(
    t_s: np.ndarray, start: np.ndarray, goal: np.ndarray, t0: float, duration: float, curvature: float
) -> np.ndarray:
    """Positions (N, 3) of a bowed minimum-jerk reach from ``start`` to ``goal``, beginning at ``t0``."""
    tau = (t_s - t0) / duration
    s = min_jerk(tau)[:, None]
    d = goal - start
    side = np.array([-d[1], d[0], 0.0])
    side = side / max(np.linalg.norm(side), 1e-9)
    bow = curvature * np.sin(np.pi * np.clip(tau, 0, 1))[:, None] * side
    return start + s * d + bow
