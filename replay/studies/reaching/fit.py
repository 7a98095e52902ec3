"""The reaching person fitted to recorded trials (``replay fit-partner LOGS --scenario reaching``).

Per trial, the hand's path (``hand/pose``, m, world frame) is fitted by least squares with the
scenario's own reach model (``replay.motion.reach_path``: a bowed minimum-jerk reach from the rest
position to the target the ``target`` event names, or, in a log without one, the object the hand
ends nearest to; quality ``targets_inferred`` counts those): the start time, the duration and the
bow. A change of mind is known only from its ``change_of_mind`` event.
The rest position is the median of the hand's first 0.2 s (the person starts after 0.3 s); the
sensor noise is the per-axis RMS of the fit's residuals. Trials with a ``change_of_mind`` event
count toward the probability of changing one's mind and are left out of the other fits (a second,
superposed reach). Per participant: the mean of the per-trial values with its standard error, and
the proportion of changed trials with its binomial error.

Quality, per participant: the residuals' RMS (m) and, for each trial left out in turn, the error
of predicting it from the others: its duration (s), and its path (m, RMS) drawn with the others'
mean duration and bow from its own fitted start.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from replay.engine import scenario_from_log
from replay.log import Log
from replay.motion import reach_path
from replay.partner_fit import Estimate, FitError, mean_estimate, proportion_estimate

REST_S = 0.2  # s of the hand's first samples averaged for its rest position


@dataclass(frozen=True)
class _Reach:
    """One trial's fitted reach: start time (s), duration (s), bow (m), the rest position it starts
    from, the residuals (N, 3; m), and the data it was fitted to."""

    t0: float
    duration: float
    bow: float
    start: np.ndarray
    residuals: np.ndarray
    t: np.ndarray
    pos: np.ndarray
    goal: np.ndarray


def _objects(log: Log, path: str) -> dict[str, np.ndarray]:
    """Object positions (m, world frame) as a pipeline sees them (``scenario_from_log``)."""
    objects = {k: np.asarray(v, dtype=float) for k, v in scenario_from_log(log)["objects"].items()}
    if not objects:
        raise FitError(path, "no objects (neither objects/<id>/pose streams nor the scenario description)")
    return objects


def inferred_target(objects: dict[str, np.ndarray], pos: np.ndarray) -> str:
    """The object a hand path (N, 3; m) ends nearest to: the target where no event names it."""
    return min(sorted(objects), key=lambda k: float(np.linalg.norm(pos[-1] - objects[k])))


def _trial(path: str, log: Log) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool, bool]:
    """The hand's times (s from the log's start) and positions, the target, whether the person
    changed their mind, and whether the target was inferred (no ``target`` event: the object the
    hand ends nearest to)."""
    hand = log.streams.get("hand/pose")
    if hand is None or len(hand) < 10:
        raise FitError(path, "no hand/pose stream (the reaching fit needs the hand's path)")
    objects = _objects(log, path)
    pos = np.asarray(hand.values[:, :3], dtype=float)
    target = next((e for e in log.events if e.kind == "target" and "object" in e.data), None)
    name = str(target.data["object"]) if target is not None else inferred_target(objects, pos)
    goal = objects.get(name)
    if goal is None:
        raise FitError(path, f"the target event names object {name!r}, not in the log")
    t = (hand.t_ns - hand.t_ns[0]) / 1e9
    changed = any(e.kind == "change_of_mind" for e in log.events)
    return t, pos, goal, changed, target is None


def _fit_reach(t: np.ndarray, pos: np.ndarray, goal: np.ndarray) -> _Reach:
    """Least-squares start time, duration and bow of one reach from its rest position."""
    start = np.median(pos[t < REST_S], axis=0) if np.any(t < REST_S) else pos[0]

    def residual(x: np.ndarray) -> np.ndarray:
        return (reach_path(t, start, goal, x[0], max(x[1], 1e-3), x[2]) - pos).ravel()

    guess = np.array([0.45, 1.0, 0.0])
    res = least_squares(
        residual, guess, bounds=([0.0, 0.1, -0.3], [float(t[-1]), 10.0, 0.3]), x_scale=[0.1, 0.1, 0.01]
    )
    t0, duration, bow = (float(v) for v in res.x)
    return _Reach(t0, duration, bow, start, res.fun.reshape(-1, 3), t, pos, goal)


def _rms(r: np.ndarray) -> float:
    return float(np.sqrt(np.mean(r**2)))


def fit(trials: list[tuple[str, Log]]) -> tuple[dict[str, Estimate], dict[str, float]]:
    """One participant's reaching style from their trials (``Scenario.fit_partner``)."""
    parsed = [_trial(path, log) for path, log in trials]
    params: dict[str, Estimate] = {
        "p_change": proportion_estimate(sum(p[3] for p in parsed), len(parsed)),
    }
    reaches = [_fit_reach(t, pos, goal) for t, pos, goal, changed, _ in parsed if not changed]
    inferred = float(sum(p[4] for p in parsed))
    if not reaches:
        return params, {"targets_inferred": inferred}
    params["duration_s"] = mean_estimate([r.duration for r in reaches])
    params["curvature"] = mean_estimate([r.bow for r in reaches])
    params["noise_m"] = mean_estimate([_rms(r.residuals) for r in reaches])
    quality = {
        "residual_rms_m": _rms(np.concatenate([r.residuals for r in reaches])),
        "trials_fitted": float(len(reaches)),
        "targets_inferred": inferred,
    }
    if len(reaches) > 1:  # each trial predicted from the others
        dur_err, path_err = [], []
        for i, r in enumerate(reaches):
            others = reaches[:i] + reaches[i + 1 :]
            d = float(np.mean([o.duration for o in others]))
            c = float(np.mean([o.bow for o in others]))
            dur_err.append(abs(d - r.duration))
            pred = reach_path(r.t, r.start, r.goal, r.t0, d, c)
            path_err.append(float(np.sqrt(np.mean(np.sum((pred - r.pos) ** 2, axis=1)))))
        quality["heldout_duration_abs_err_s"] = float(np.mean(dur_err))
        quality["heldout_path_rms_m"] = float(np.mean(path_err))
    return params, quality


__all__ = ["fit"]
