"""Co-manipulation metrics: effort, motion, parking quality and interaction-pattern recognition.

The world (``run.world``) of a co-manipulation run has ``human/wrench`` (N, the human's push on
the box), ``object/pose`` (m, the box centre) and, when synthesised or re-simulated,
``truth/pattern`` (the ground-truth pattern index, WH = 0, CD = 1, CP = 2); the run's outputs
have the pipeline's ``debug/pattern`` (after its voting buffer) and ``debug/pattern_raw``
(before). The parking target is the last target the person was shown (``target_shown``
events, with ``x``/``y`` in m). These definitions are ours, written for the quantities the study
names. Every metric is taken in the horizontal (xy) plane from ``trial_start`` to the trial's end.
"""

from __future__ import annotations

import numpy as np

from ..log import Stream
from ..run import Run
from .registry import metric
from .signals import held_at

FAMILY_EFFORT, FAMILY_PARKING, FAMILY_PATTERN = "comanipulation effort", "parking", "pattern recognition"
DEFAULT_ZONE_M = 0.05  # parking-zone radius when the scenario does not give one


def _trial(run: Run, name: str) -> Stream | None:
    """``name`` of the world from the trial's start (``trial_start``) to its end (``trial_end``)."""
    s = run.world.streams.get(name)
    if s is None or not len(s):
        return None
    starts = [e.t_ns for e in run.world.events if e.kind == "trial_start"]
    ends = [e.t_ns for e in run.world.events if e.kind == "trial_end"]
    part = s.between(starts[0] if starts else int(s.t_ns[0]), (ends[-1] if ends else int(s.t_ns[-1])) + 1)
    return part if len(part) else None


def _xy(s: Stream, a: str = "x", b: str = "y") -> np.ndarray:
    return s.values[:, [s.columns.index(a), s.columns.index(b)]]


def _velocity(run: Run) -> tuple[np.ndarray, np.ndarray] | None:
    """(times in ns, box velocity in the plane in m/s): ``object/twist`` when present, else
    central differences of ``object/pose``."""
    tw = _trial(run, "object/twist")
    if tw is not None and {"vx", "vy"} <= set(tw.columns):
        return tw.t_ns, _xy(tw, "vx", "vy")
    pose = _trial(run, "object/pose")
    if pose is None or len(pose) < 3:
        return None
    return pose.t_ns, np.gradient(_xy(pose), pose.t_ns / 1e9, axis=0)


@metric("human_force", "N", FAMILY_EFFORT, lower_is_better=True)
def human_force(run: Run) -> float:
    """Mean magnitude of the human's force on the box in the horizontal plane (|F_H,xy|) over the trial."""
    s = _trial(run, "human/wrench")
    return float(np.linalg.norm(_xy(s, "fx", "fy"), axis=1).mean()) if s is not None else float("nan")


@metric("object_velocity", "m/s", FAMILY_EFFORT, lower_is_better=False)
def object_velocity(run: Run) -> float:
    """Mean speed of the box in the horizontal plane over the trial."""
    v = _velocity(run)
    return float(np.linalg.norm(v[1], axis=1).mean()) if v is not None else float("nan")


@metric("human_power", "W", FAMILY_EFFORT, lower_is_better=True)
def human_power(run: Run) -> float:
    """Mean absolute mechanical power the human puts into the box, |F_H,xy · v_xy|, over the trial
    (pushing and braking both cost effort, so the absolute value)."""
    s, v = _trial(run, "human/wrench"), _velocity(run)
    if s is None or v is None:
        return float("nan")
    vel = held_at(Stream("v", v[0], v[1], ("vx", "vy")), s.t_ns)
    ok = np.isfinite(vel).all(axis=1)
    return float(np.abs((_xy(s, "fx", "fy")[ok] * vel[ok]).sum(axis=1)).mean()) if ok.any() else float("nan")


def _parking(run: Run) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, float]]:
    """Per sub-task (times ns, box xy, its final target xy, zone radius m) for the parking metrics.

    A sub-task runs from its first ``target_shown`` event to its ``subtask_end`` (else the
    trial's end); its final target is the last one shown in it (events carry ``subtask``)."""
    pose = _trial(run, "object/pose")
    shown = [e for e in run.world.events if e.kind == "target_shown" and "x" in e.data]
    if pose is None or len(pose) < 2 or not shown:
        return []
    ends = {int(e.data.get("subtask", 0)): e.t_ns for e in run.world.events if e.kind == "subtask_end"}
    out = []
    for k in sorted({int(e.data.get("subtask", 0)) for e in shown}):
        mine = [e for e in shown if int(e.data.get("subtask", 0)) == k]
        part = pose.between(mine[0].t_ns, ends.get(k, int(pose.t_ns[-1])) + 1)
        if len(part) < 2:
            continue
        target = np.array([float(mine[-1].data["x"]), float(mine[-1].data["y"])])
        out.append((part.t_ns, _xy(part), target, float(mine[-1].data.get("radius_m", DEFAULT_ZONE_M))))
    return out


def _per_subtask(run: Run, fn) -> float:
    """The mean over sub-tasks of ``fn(t, xy, target, radius)`` (NaN values left out)."""
    values = [fn(*p) for p in _parking(run)]
    values = [v for v in values if np.isfinite(v)]
    return float(np.mean(values)) if values else float("nan")


def _settling(t: np.ndarray, xy: np.ndarray, target: np.ndarray, r: float) -> float:
    inside = np.linalg.norm(xy - target, axis=1) <= r
    if not inside[-1]:
        return (t[-1] - t[0]) / 1e9
    outside = np.flatnonzero(~inside)
    entry = t[outside[-1] + 1] if outside.size else t[0]
    return (int(entry) - int(t[0])) / 1e9


def _overshoots(t: np.ndarray, xy: np.ndarray, target: np.ndarray, r: float) -> float:
    axis = target - xy[0]
    length = float(np.linalg.norm(axis))
    if length < r:
        return 0.0
    along = (xy - xy[0]) @ (axis / length)  # m along the approach line
    beyond = along > length + r
    return float(np.count_nonzero(np.diff(beyond.astype(int)) == 1) + int(beyond[0]))


def _rise(t: np.ndarray, xy: np.ndarray, target: np.ndarray, r: float) -> float:
    axis = target - xy[0]
    length = float(np.linalg.norm(axis))
    if length < r:
        return float("nan")  # started inside the zone: nothing to rise
    frac = (xy - xy[0]) @ axis / length**2
    lo, hi = np.flatnonzero(frac >= 0.1), np.flatnonzero(frac >= 0.9)
    if not lo.size or not hi.size:
        return float("nan")
    return (int(t[hi[0]]) - int(t[lo[0]])) / 1e9


@metric("settling_time", "s", FAMILY_PARKING, lower_is_better=True)
def settling_time(run: Run) -> float:
    """Seconds from a sub-task's first target until the box enters its final parking zone for the
    last time (and stays there; the whole sub-task when it never stays), mean over sub-tasks."""
    return _per_subtask(run, _settling)


@metric("overshoots", "count", FAMILY_PARKING, lower_is_better=True)
def overshoots(run: Run) -> float:
    """Times the box passes beyond a sub-task's final target, along the line from where the sub-task
    started to the target, by more than the zone radius (each excursion once), mean over sub-tasks."""
    return _per_subtask(run, _overshoots)


@metric("rise_time", "s", FAMILY_PARKING, lower_is_better=True)
def rise_time(run: Run) -> float:
    """Seconds the box takes to go from 10 % to 90 % of the way from where a sub-task started to its
    final target (along the approach line, first crossings), mean over sub-tasks."""
    return _per_subtask(run, _rise)


@metric("parking_error", "m", FAMILY_PARKING, lower_is_better=True)
def parking_error(run: Run) -> float:
    """Distance between the box and a sub-task's final target at the sub-task's end, mean over sub-tasks."""
    return _per_subtask(run, lambda t, xy, target, r: float(np.linalg.norm(xy[-1] - target)))


def _patterns(run: Run, stream: str) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(ticks ns, predicted index, true index) on the run's ticks that have a truth; None when
    the pipeline predicts no pattern at all (index -1 throughout: a mode without a classifier).
    Ticks where a classifying pipeline has no prediction yet count as wrong."""
    truth = run.world.streams.get("truth/pattern")
    pred = run.outputs.streams.get(stream)
    if truth is None or pred is None or not len(truth) or not len(pred):
        return None
    if not (pred.values[:, 0] >= 0).any():
        return None
    held = held_at(truth, pred.t_ns)[:, 0]
    ok = np.isfinite(held) & (held >= 0)
    return pred.t_ns[ok], pred.values[ok, 0], held[ok]


@metric("pattern_accuracy", "1", FAMILY_PATTERN, lower_is_better=False)
def pattern_accuracy(run: Run) -> float:
    """Fraction of control ticks at which the pipeline's pattern (after its voting buffer) equals the
    ground truth (``truth/pattern``)."""
    r = _patterns(run, "debug/pattern")
    return float((r[1] == r[2]).mean()) if r is not None and len(r[0]) else float("nan")


@metric("pattern_accuracy_raw", "1", FAMILY_PATTERN, lower_is_better=False)
def pattern_accuracy_raw(run: Run) -> float:
    """Fraction of control ticks at which the classifier's own output, before the voting buffer
    (``debug/pattern_raw``), equals the ground truth."""
    r = _patterns(run, "debug/pattern_raw")
    return float((r[1] == r[2]).mean()) if r is not None and len(r[0]) else float("nan")


@metric("detection_latency", "s", FAMILY_PATTERN, lower_is_better=True)
def detection_latency(run: Run) -> float:
    """Mean seconds from each onset of a true conflict (truth turning from WH to CD or CP) to the
    first tick at which the pipeline reports that conflict; onsets never detected before the
    conflict ends count with the conflict's whole duration."""
    r = _patterns(run, "debug/pattern")
    if r is None or not len(r[0]):
        return float("nan")
    t, pred, truth = r
    onsets = np.flatnonzero((truth[1:] != 0) & (truth[:-1] == 0)) + 1
    delays = []
    for i in onsets:
        same = truth[i:] == truth[i]
        end = i + (np.argmin(same) if not same.all() else len(same))
        hit = np.flatnonzero(pred[i:end] == truth[i])
        delays.append((int(t[i + hit[0]] if hit.size else t[end - 1]) - int(t[i])) / 1e9)
    return float(np.mean(delays)) if delays else float("nan")


@metric("pattern_cd_cp_confusion", "1", FAMILY_PATTERN, lower_is_better=True)
def pattern_cd_cp_confusion(run: Run) -> float:
    """Of the control ticks whose true pattern is a conflict (CD or CP), the fraction the pipeline
    (after its voting buffer) reports as the other conflict: CD taken for CP or CP for CD."""
    r = _patterns(run, "debug/pattern")
    if r is None:
        return float("nan")
    _, pred, truth = r
    conflict = truth > 0
    if not conflict.any():
        return float("nan")
    other = 3 - truth[conflict]  # CD (1) <-> CP (2)
    return float((pred[conflict] == other).mean())


def _damping_and_truth(run: Run) -> tuple[np.ndarray, np.ndarray, float] | None:
    """(damping N·s/m, true pattern index, the rendered b_a) on the run's control ticks that have a
    ground truth (>= 0), from the pipeline's ``debug/damping`` and the world's ``truth/pattern``."""
    truth = run.world.streams.get("truth/pattern")
    damp = run.outputs.streams.get("debug/damping")
    if truth is None or damp is None or not len(truth) or not len(damp):
        return None
    held = held_at(truth, damp.t_ns)[:, 0]
    ok = np.isfinite(held) & (held >= 0)
    if not ok.any():
        return None
    from ..pipelines.admittance import B_A

    b_a = float((run.config.params or {}).get("b_a", B_A))
    return damp.values[ok, 0], held[ok], b_a


@metric("cp_damping_share", "1", FAMILY_PATTERN, lower_is_better=True)
def cp_damping_share(run: Run) -> float:
    """Fraction of control ticks (those with a ground truth) at which the robot renders more than its
    admittance damping b_a (``debug/damping`` > b_a): the time spent in parking-conflict (CP)
    damping. To be read beside ``true_cp_share``: a classifier that brakes where the person is
    not parking makes it larger."""
    r = _damping_and_truth(run)
    return float((r[0] > r[2] + 1e-9).mean()) if r is not None else float("nan")


@metric("true_cp_share", "1", FAMILY_PATTERN, lower_is_better=True)
def true_cp_share(run: Run) -> float:
    """Fraction of control ticks (those with a ground truth) whose true pattern is CP, the
    reference for ``cp_damping_share``."""
    r = _damping_and_truth(run)
    return float((r[1] == 2).mean()) if r is not None else float("nan")
