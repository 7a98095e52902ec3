"""Haptic features of physical co-manipulation: how two agents' forces and torques combine.

These are this project's definitions (the source studies name the features but do not give
formulas we could check). For the wrenches F_H (human) and F_R (robot) applied to one
object, each projected onto a plane (xy, xz or yz), and F_net = F_H + F_R:

- individual efficiency of agent k: ``max(0, F_k · F_net) / (|F_k| |F_net|)``, the part of
  the agent's effort that goes where the object is pushed;
- team efficiency: ``|F_net| / (|F_H| + |F_R|)``, 1 when both push the same way, 0 when they
  only squeeze the object;
- negotiation efficiency: ``(1 + cos∠(F_H, F_R)) / 2``, 1 aligned, 1/2 perpendicular, 0 opposed;
- similarity: ``min(|F_H|, |F_R|) / max(|F_H|, |F_R|)``, how equal the two efforts are.

The same five are taken for the torques (columns tx ty tz): 5 × 2 × 3 = 30 features, all in
[0, 1]. Where a norm is below the noise floor (``min_force_n`` for forces, ``min_torque_nm``
for torques) the ratios are not defined; we then use: individual efficiency 0 (an agent that
does not push, or a net push of nothing, wastes nothing and achieves nothing), team efficiency
1 when neither agent pushes (nothing is lost to squeezing), negotiation 1 when neither pushes
and 1/2 when only one does (no agreement and no disagreement), similarity 1 when neither pushes
(a zero over a non-zero norm gives 0 by the formula itself).

The extractor filters the 12 wrench channels causally (a Butterworth low-pass designed by
scipy, run by ``scipy.signal.lfilter`` with its state carried from call to call, so one call
on a whole block gives the same numbers as one call per tick) at the control rate.
"""

from __future__ import annotations

from math import sqrt

import numpy as np
from scipy import signal

#: Bump when a definition or a default below changes: saved models check it.
FEATURE_VERSION = "haptic-1"

PLANES = {"xy": (0, 1), "xz": (0, 2), "yz": (1, 2)}
KINDS = {"force": 0, "torque": 3}  # first column of the kind in a (fx fy fz tx ty tz) wrench
#: (name, role): individual features describe one agent, dyadic ones the pair.
MEASURES = (
    ("efficiency_h", "individual"),
    ("efficiency_r", "individual"),
    ("team", "dyadic"),
    ("negotiation", "dyadic"),
    ("similarity", "dyadic"),
)
FEATURE_NAMES = tuple(f"{k}_{p}_{m}" for k in KINDS for p in PLANES for m, _ in MEASURES)
FORCE_FEATURE_NAMES = tuple(n for n in FEATURE_NAMES if n.startswith("force_"))


def feature_groups() -> dict[str, list[str]]:
    """Feature names by plane (``plane:xy``), kind (``kind:force``) and role (``role:dyadic``)."""
    groups: dict[str, list[str]] = {}
    roles = dict(MEASURES)
    for name in FEATURE_NAMES:
        kind, plane, measure = name.split("_", 2)
        for key in (f"plane:{plane}", f"kind:{kind}", f"role:{roles[measure]}"):
            groups.setdefault(key, []).append(name)
    return groups


def _plane_features(a: np.ndarray, b: np.ndarray, floor: float) -> np.ndarray:
    """The five measures for (T, 2) vectors ``a`` (human) and ``b`` (robot): (T, 5).

    Written operation for operation as ``_plane_features_1`` (the per-tick path), so both give
    the same bits.
    """
    ax, ay, bx, by = a[:, 0], a[:, 1], b[:, 0], b[:, 1]
    nx, ny = ax + bx, ay + by
    na, nb, nn = np.sqrt(ax * ax + ay * ay), np.sqrt(bx * bx + by * by), np.sqrt(nx * nx + ny * ny)
    on_a, on_b, on_net = na >= floor, nb >= floor, nn >= floor
    with np.errstate(divide="ignore", invalid="ignore"):
        eff_a = np.where(on_a & on_net, np.maximum(0.0, ax * nx + ay * ny) / (na * nn), 0.0)
        eff_b = np.where(on_b & on_net, np.maximum(0.0, bx * nx + by * ny) / (nb * nn), 0.0)
        team = np.where(on_a | on_b, nn / (na + nb), 1.0)
        nego = np.where(
            on_a & on_b, (1.0 + (ax * bx + ay * by) / (na * nb)) / 2.0, np.where(on_a | on_b, 0.5, 1.0)
        )
        sim = np.where(on_a | on_b, np.minimum(na, nb) / np.maximum(na, nb), 1.0)
    out = np.stack([eff_a, eff_b, team, nego, sim], axis=1)
    return np.clip(out, 0.0, 1.0)  # rounding can put a ratio of equal norms a hair above 1


def _clip(v: float) -> float:
    return 0.0 if v < 0.0 else 1.0 if v > 1.0 else v


def _plane_features_1(ax: float, ay: float, bx: float, by: float, floor: float) -> list[float]:
    """``_plane_features`` for one tick in plain floats: numpy's overhead dominates at this size."""
    nx, ny = ax + bx, ay + by
    na, nb, nn = sqrt(ax * ax + ay * ay), sqrt(bx * bx + by * by), sqrt(nx * nx + ny * ny)
    on_a, on_b, on_net = na >= floor, nb >= floor, nn >= floor
    eff_a = max(0.0, ax * nx + ay * ny) / (na * nn) if on_a and on_net else 0.0
    eff_b = max(0.0, bx * nx + by * ny) / (nb * nn) if on_b and on_net else 0.0
    team = nn / (na + nb) if on_a or on_b else 1.0
    if on_a and on_b:
        nego = (1.0 + (ax * bx + ay * by) / (na * nb)) / 2.0
    else:
        nego = 0.5 if on_a or on_b else 1.0
    sim = min(na, nb) / max(na, nb) if on_a or on_b else 1.0
    return [_clip(eff_a), _clip(eff_b), _clip(team), _clip(nego), _clip(sim)]


def haptic_features(
    f_h: np.ndarray, f_r: np.ndarray, min_force_n: float = 0.5, min_torque_nm: float = 0.05
) -> np.ndarray:
    """The 30 features (columns in ``FEATURE_NAMES`` order) of (T, 6) wrenches: (T, 30).

    Pure and unfiltered: filter the wrenches first (``HapticFeatureExtractor`` does).
    """
    f_h, f_r = np.atleast_2d(np.asarray(f_h, float)), np.atleast_2d(np.asarray(f_r, float))
    if f_h.shape != f_r.shape or f_h.shape[1] != 6:
        raise ValueError(f"wrenches must both be (T, 6), not {f_h.shape} and {f_r.shape}")
    parts = []
    for first in KINDS.values():
        floor = min_force_n if first == 0 else min_torque_nm
        for i, j in PLANES.values():
            cols = [first + i, first + j]
            parts.append(_plane_features(f_h[:, cols], f_r[:, cols], floor))
    return np.concatenate(parts, axis=1)


class HapticFeatureExtractor:
    """Causal, filtered haptic features at the control rate (default 125 Hz).

    ``update`` takes one tick's two wrenches (N, N·m, one common frame); ``transform`` a whole
    block. The filter starts in its steady state for the first sample seen, so there is no
    start-up transient; rows with a NaN (a stream not started yet) give NaN features and leave
    the filter untouched.
    """

    def __init__(
        self,
        rate_hz: float = 125.0,
        cutoff_hz: float = 5.0,
        order: int = 2,
        min_force_n: float = 0.5,
        min_torque_nm: float = 0.05,
    ) -> None:
        if not 0 < cutoff_hz < rate_hz / 2:
            raise ValueError(
                f"the cutoff ({cutoff_hz} Hz) must lie between 0 and half the rate ({rate_hz} Hz)"
            )
        self.rate_hz, self.cutoff_hz, self.order = rate_hz, cutoff_hz, order
        self.min_force_n, self.min_torque_nm = min_force_n, min_torque_nm
        self.b, self.a = signal.butter(order, cutoff_hz, fs=rate_hz)
        self._zi_unit = signal.lfilter_zi(self.b, self.a)  # steady state for a unit step
        self._b, self._a = [float(v) for v in self.b], [float(v) for v in self.a[1:]]
        self.reset()

    def reset(self) -> None:
        # the filter's state, ``order`` lists of 12 floats, once the first finite sample came;
        # plain lists because ``update`` works on plain floats
        self._zi: list[list[float]] | None = None

    def _start(self, x0: np.ndarray) -> None:
        if self._zi is None:
            self._zi = (self._zi_unit[:, None] * np.asarray(x0)[None, :]).tolist()

    def _filter(self, x: np.ndarray) -> np.ndarray:
        """Filter (T, 12) finite rows, carrying the state."""
        self._start(x[0])
        y, zi = signal.lfilter(self.b, self.a, x, axis=0, zi=np.array(self._zi))
        self._zi = zi.tolist()
        return y

    def transform(self, f_h: np.ndarray, f_r: np.ndarray) -> np.ndarray:
        """Features of (T, 6) wrench blocks: (T, 30); the same numbers as T calls of ``update``."""
        x = np.concatenate([np.atleast_2d(f_h), np.atleast_2d(f_r)], axis=1).astype(float)
        out = np.full((len(x), len(FEATURE_NAMES)), np.nan)
        ok = np.isfinite(x).all(axis=1)
        if ok.any():
            y = self._filter(x[ok])
            out[ok] = haptic_features(y[:, :6], y[:, 6:], self.min_force_n, self.min_torque_nm)
        return out

    def update(self, f_h: np.ndarray, f_r: np.ndarray) -> np.ndarray:
        """One tick: (6,) and (6,) wrenches in, (30,) features out (NaN while either is NaN).

        The same arithmetic as ``transform`` (scipy's transposed direct form, then the
        features) in plain floats, which is about ten times faster for one row.
        """
        x = [*map(float, f_h), *map(float, f_r)]
        if any(v != v for v in x):  # NaN
            return np.full(len(FEATURE_NAMES), np.nan)
        if self.order != 2:  # the plain-float filter below is written for second order
            return self.transform(np.reshape(f_h, (1, 6)), np.reshape(f_r, (1, 6)))[0]
        self._start(np.asarray(x))
        b0, b1, b2 = self._b
        a1, a2 = self._a
        z0, z1 = self._zi
        y = [0.0] * 12
        for c in range(12):
            xn = x[c]
            yn = z0[c] + b0 * xn
            z0[c] = z1[c] + b1 * xn - a1 * yn
            z1[c] = b2 * xn - a2 * yn
            y[c] = yn
        out: list[float] = []
        for first in KINDS.values():
            floor = self.min_force_n if first == 0 else self.min_torque_nm
            for i, j in PLANES.values():
                out += _plane_features_1(
                    y[first + i], y[first + j], y[6 + first + i], y[6 + first + j], floor
                )
        return np.array(out)


__all__ = [
    "FEATURE_NAMES",
    "FEATURE_VERSION",
    "FORCE_FEATURE_NAMES",
    "HapticFeatureExtractor",
    "feature_groups",
    "haptic_features",
]
