"""Small signal helpers the metrics share: positions, speeds, derivatives on log time."""

from __future__ import annotations

import numpy as np

from ..log import Log, Stream


def positions(log: Log, name: str) -> Stream | None:
    """The x, y, z part of a pose stream (m), or None when the log lacks it or it is empty."""
    s = log.streams.get(name)
    if s is None or len(s) == 0 or not {"x", "y", "z"} <= set(s.columns):
        return None
    cols = [s.columns.index(c) for c in ("x", "y", "z")]
    return Stream(name, s.t_ns, s.values[:, cols], ("x", "y", "z"), ("m",) * 3, s.frame)


def speeds(p: Stream) -> tuple[np.ndarray, np.ndarray]:
    """(interval durations in s, speed over each interval in m/s) of a position stream."""
    dt = np.diff(p.t_ns) / 1e9
    step = np.linalg.norm(np.diff(p.values, axis=0), axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return dt, np.where(dt > 0, step / dt, 0.0)


def derivative(values: np.ndarray, t_s: np.ndarray, order: int) -> np.ndarray:
    """The ``order``-th time derivative by repeated central differences (non-uniform times allowed)."""
    out = values
    for _ in range(order):
        out = np.gradient(out, t_s, axis=0)
    return out


def held_at(s: Stream, t_ns: np.ndarray) -> np.ndarray:
    """Zero-order hold of ``s`` at times ``t_ns`` (NaN before its first sample)."""
    idx = np.searchsorted(s.t_ns, t_ns, side="right") - 1
    out = np.full((len(t_ns), s.values.shape[1]), np.nan)
    ok = idx >= 0
    out[ok] = s.values[idx[ok]]
    return out


#: cut-off of the low-pass filter applied to positions before speeds, path lengths and jerk:
#: human reaching has little power above 6 Hz, sensor noise has a lot
MOTION_CUTOFF_HZ = 6.0


def smoothed(p: Stream, cutoff_hz: float = MOTION_CUTOFF_HZ) -> Stream:
    """Positions low-pass filtered (2nd-order Butterworth, zero phase, at the median sample rate).

    Too short a stream (or one sampled too slowly for the cut-off) is returned unchanged.
    """
    from scipy.signal import butter, filtfilt

    if len(p) < 16:
        return p
    dt = np.median(np.diff(p.t_ns)) / 1e9
    nyquist = 0.5 / dt if dt > 0 else 0.0
    if cutoff_hz >= nyquist:
        return p
    b, a = butter(2, cutoff_hz / nyquist)
    # pad (odd extension) over about three periods of the cut-off, so that the filter's start-up
    # transient dies out before the data: a straight line then comes out straight
    pad = min(len(p) - 1, int(3 * 2 * nyquist / cutoff_hz))
    return Stream(p.name, p.t_ns, filtfilt(b, a, p.values, axis=0, padlen=pad), p.columns, p.units, p.frame)
