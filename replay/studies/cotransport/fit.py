"""The co-transport person fitted to recorded trials (``replay fit-partner LOGS``).

The fit inverts the person of ``human.py`` on a recording: the events say which spot the person
adopted when (``target``), which reaches began toward a decoy (``change_of_mind``, at its tick) and
when each goal was reached (``reached``); ``human/wrench`` (1 kHz, N, world frame) is the person's
force and ``robot/ee_pose`` (100 Hz, m, world frame) the tray's grasp point. Per trial:

- **Desired point.** Given a reach's start tick ``t_go`` (after its reaction delay), the mean speed
  and the re-planning interval, the person's desired point is rebuilt exactly as the model makes
  it: a minimum-jerk plan from the observed state (position, and backward-difference velocity and
  acceleration of the 50 Hz observations) at every re-plan tick, to the goal, in the time left of
  the reach (``max(0.6 s, distance / speed)`` from ``t_go``, at least 0.3 s); a change of mind
  re-plans at its tick; after the dwell the point rests at the goal.
- **Impedance by least squares.** The person's planar force is linear in (B_ff, K_h, D_h):
  ``F = B_ff v_d + K_h (x_d - x) + D_h (v_d - v)`` through the known 40 ms muscle lag
  (``world.TAU_MUSCLE_S``), so the three are a ``lstsq`` of the recorded fx, fy on the lagged
  regressors (x, v of the tray at 1 kHz from a cubic spline of the 100 Hz poses). The force limit
  is the clip level that best explains the samples the unclipped model overshoots; a trial whose
  model force never reaches the limit does not identify it (NaN for that trial).
- **Timing.** ``t_go`` per reach (every 20 ms tick after the adoption), the re-planning interval
  (ticks) and the speed minimise the force residual, the impedance profiled out. The residual is
  sharp in the re-planning phase but a start one interval off with a faster speed fits nearly as
  well, so: each reach's start and speed on its own samples (all ticks on a coarse speed grid,
  the best refined); a re-planning interval other than 7 ticks is tried on the worst reach when
  its residual is above 1.25x the tremor's floor (the fz tremor gives the floor); the trial's one
  speed is the median of its reaches' best; the starts again at that speed; a trial that pushes
  at its limit is searched once more with the clipped model. ``delay_s`` is the median over the
  trial's reaches of ``t_go - t_adopt`` less half a tick (the reach starts at the first tick after
  its delay) over the model's mean per-reach factor E[U(0.8, 1.25)] = 1.025; ``dwell_s`` the mean
  time from ``reached`` to the next ``target`` less half a tick.
- **Model-free.** ``lift_n`` is the mean of fz; fz's fluctuation is the tremor alone (half of the
  planar one) plus white sensor noise, so ``tremor_n`` and ``tremor_tau_s`` come from fitting
  ``s^2 a^k`` to its autocovariance at lags 1..60 ms. ``p_change`` is the share of reaches that
  began toward a decoy (over all the participant's reaches; binomial error).

Identified only to the control tick: the re-planning interval (a re-plan falls on the first 20 ms
tick after the interval, so the recording gives ``ceil(replan_s / 20 ms)``; reported as the middle
of that 20 ms bin). Not identified, left to the population (the simulated participant of the log's
metadata, as ``hand_over`` fills them): the wrist's yaw stiffness, damping and tremor
(``wrist_k``, ``wrist_d``, ``wrist_tremor_nm``: the goal headings are not recorded, and the torque
the wrist adds is below the 0.15 N x 1 m lever noise of ``human/wrench``'s tz) and the speed of a
trial whose every reach is shorter than 0.6 s at that speed (the minimum duration binds; NaN).

Quality, per participant: the force residual's RMS (N; tremor and sensor noise are its floor)
and, for each trial left out in turn, its force predicted with the others' mean impedance, force
limit, speed and re-planning interval from its own reach starts (N, RMS), and its dwell and lift
against the others' means.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.optimize import least_squares, minimize_scalar
from scipy.signal import lfilter

from replay.log import Log
from replay.partner_fit import Estimate, FitError, mean_estimate, proportion_estimate

from .human import MIN_LEFT_S
from .world import CONTROL_HZ, FORCE_NOISE_N, PHYSICS_DT_NS, TAU_MUSCLE_S

DT_NS = int(round(1e9 / CONTROL_HZ))  # the person's decision tick (20 ms)
H_S = PHYSICS_DT_NS * 1e-9  # the physics step (1 ms)
LAG_A = math.exp(-H_S / TAU_MUSCLE_S)  # the muscle lag's per-millisecond pole
DELAY_FACTOR = 1.025  # E[U(0.8, 1.25)]: the plan's mean per-reach factor on the reaction delay
MIN_DUR_S = 0.6  # a reach's shortest planned duration (``human.min_jerk_duration``)
GO_MAX_S = 0.8  # s: the longest reaction delay scanned after a target is adopted
REPLAN_TICKS = range(4, 12)  # re-planning intervals scanned (x 20 ms)
REPLAN_FIRST = (7, 8, 6, 9, 5, 10, 11, 4)  # the order they are tried in (0.14 s the centre)
SPEED_STEP = 1.4  # the coarse speed grid's ratio
#: m/s: the coarse grid of a reach's speed search (geometric, 0.13 to 0.50)
SPEED_GRID = tuple(round(0.13 * SPEED_STEP**i, 3) for i in range(5))
REFINE = 5  # the best grid points refined in speed
SUSPECT = 1.25  # a reach whose residual is above this times the tremor's floor is searched again
TREMOR_LAGS = 60  # ms of fz autocovariance fitted
CLIP_GAIN = 0.03  # a force limit is kept where clipping lowers the force residual by this share
FMAX_DROP_S = 0.2  # s after a clipped sample that the muscle lag still carries it


@dataclass
class _Reach:
    """One reach as the events give it: adoption tick, the decoy leg's switch tick (or -1), the
    reached tick (or -1: the recording ended first), its goal (x, y; m) and the decoy's (or None)."""

    adopt: int
    switch: int
    reached: int
    goal: tuple[float, float]
    decoy: tuple[float, float] | None
    goal_index: int
    decoy_index: int


@dataclass
class _Trial:
    """One recording prepared for the fit (times in ns on the log's clock)."""

    path: str
    t0: int
    reaches: list[_Reach]
    dwells: list[float]  # s: reached -> next adoption
    tick_pos: np.ndarray  # (ticks, 2) the grasp point at each 20 ms tick (m)
    tau: np.ndarray  # (N,) ns: the time each force sample's command was computed (sample - 1 ms)
    x: np.ndarray  # (N, 2) the tray at tau (m)
    v: np.ndarray  # (N, 2) its velocity (m/s)
    f: np.ndarray  # (N, 2) recorded fx, fy (N)
    fz: np.ndarray  # recorded fz (N)
    end: int  # ns: the recording's last force sample
    # the fitted latents and estimates
    go: list[int] = field(default_factory=list)
    replan_ticks: int = 7
    speed: float = 0.28
    theta: np.ndarray = field(default_factory=lambda: np.zeros(3))
    fmax: float = math.inf
    mask: np.ndarray | None = None
    residual: np.ndarray | None = None


def _stream(log: Log, path: str, name: str, why: str, rows: int = 10):
    s = log.streams.get(name)
    if s is None or len(s) < rows:
        raise FitError(path, f"no {name} stream ({why})")
    return s


def _reaches(path: str, log: Log, t0: int) -> tuple[list[_Reach], list[float]]:
    """The reaches and dwells the events record (``target``, ``change_of_mind``, ``reached``)."""
    kinds = ("target", "change_of_mind", "reached")
    events = sorted((e for e in log.events if e.kind in kinds), key=lambda e: e.t_ns)
    if not any(e.kind == "target" for e in events):
        raise FitError(path, "no target event (the fit needs the spots the person adopted)")
    spots: dict[int, tuple[float, float]] = {}
    reaches: list[_Reach] = []
    dwells: list[float] = []
    switched_at = -1
    last_reached = -1
    for e in events:
        if e.kind == "change_of_mind":
            switched_at = int(e.t_ns)
            continue
        if e.kind == "target":
            if "x" not in e.data or "y" not in e.data:
                raise FitError(path, "target event without x, y (the fit needs the spot's position)")
            i = int(e.data.get("index", len(spots)))
            spots[i] = (float(e.data["x"]), float(e.data["y"]))
            if switched_at == int(e.t_ns) and reaches:  # the decoy leg ends: the goal is adopted
                r = reaches[-1]
                r.decoy, r.decoy_index = r.goal, r.goal_index
                r.goal, r.goal_index, r.switch = spots[i], i, int(e.t_ns)
            else:
                if last_reached >= 0:
                    dwells.append((int(e.t_ns) - last_reached) * 1e-9)
                reaches.append(_Reach(int(e.t_ns), -1, -1, spots[i], None, i, -1))
            continue
        if reaches:  # reached
            reaches[-1].reached = int(e.t_ns)
            last_reached = int(e.t_ns)
    return reaches, dwells


def _prepare(path: str, log: Log) -> _Trial:
    """The streams and events the fit needs, or a FitError naming what is missing."""
    hw = _stream(log, path, "human/wrench", "the fit needs the person's force")
    pose = _stream(log, path, "robot/ee_pose", "the fit needs the tray's motion")
    t0 = int(pose.t_ns[0])
    reaches, dwells = _reaches(path, log, t0)
    p = np.asarray(pose.values[:, :2], dtype=float)
    ticks = np.arange(t0, int(pose.t_ns[-1]) + 1, DT_NS)
    at = np.clip(np.searchsorted(pose.t_ns, ticks, side="right") - 1, 0, len(pose) - 1)
    spline = CubicSpline((pose.t_ns - t0) * 1e-9, p, axis=0)
    keep = hw.t_ns > t0  # the sample at t0 is the initial reading, before any command
    tau = hw.t_ns[keep] - PHYSICS_DT_NS
    s = (tau - t0) * 1e-9
    x = spline(s)
    # semi-implicit Euler: the velocity that brought the tray to x(tau) over the last millisecond
    v = spline(s - 0.5 * H_S, 1)
    w = np.asarray(hw.values[keep], dtype=float)
    return _Trial(path, t0, reaches, dwells, p[at], tau, x, v, w[:, :2], w[:, 2], int(hw.t_ns[-1]))


def _observed(tr: _Trial, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The person's observed state at ticks ``t`` (ns): position, and the backward-difference
    velocity and acceleration of the 20 ms observations (``CotransportHuman._state``)."""
    k = (t - tr.t0) // DT_NS
    p2 = tr.tick_pos[k]
    p1 = tr.tick_pos[np.maximum(k - 1, 0)]
    p0 = tr.tick_pos[np.maximum(k - 2, 0)]
    dt = DT_NS * 1e-9
    v2 = np.where((k >= 1)[:, None], (p2 - p1) / dt, 0.0)
    v1 = (p1 - p0) / dt
    a = np.where((k >= 2)[:, None], (v2 - v1) / dt, 0.0)
    return p2, v2, a


def _quintics(p0, v0, a0, pf, d) -> np.ndarray:
    """Coefficients (n, 6, 2) of minimum-jerk plans (``minjerk.quintic``, vectorised over plans)."""
    d = d[:, None]
    h = pf - p0
    c3 = (20.0 * h - 12.0 * v0 * d - 3.0 * a0 * d * d) / (2.0 * d**3)
    c4 = (-30.0 * h + 16.0 * v0 * d + 3.0 * a0 * d * d) / (2.0 * d**4)
    c5 = (12.0 * h - 6.0 * v0 * d - a0 * d * d) / (2.0 * d**5)
    return np.stack([p0, v0, 0.5 * a0, c3, c4, c5], axis=1)


def _reach_plans(tr: _Trial, j: int, go: int, speed: float, replan_ticks: int):
    """Reach ``j``'s plans from its start tick ``go``: re-plans every ``replan_ticks`` ticks from
    the observed state to the target in the time left (a decoy leg, then the goal from the change
    of mind), until it is reached. Returns start ticks (ns), durations (s), coefficients (n, 6, 2)."""
    r = tr.reaches[j]
    stop = r.reached if r.reached >= 0 else tr.end + DT_NS
    legs = [(go, r.switch, r.decoy), (r.switch, stop, r.goal)] if r.switch >= 0 else [(go, stop, r.goal)]
    out = []
    for t_go, t_stop, goal in legs:
        if t_stop <= t_go:
            continue
        t = np.arange(t_go, t_stop, replan_ticks * DT_NS, dtype=np.int64)
        p, v, a = _observed(tr, t)
        dist = math.hypot(goal[0] - p[0, 0], goal[1] - p[0, 1])
        end = t_go + int(round(max(MIN_DUR_S, dist / speed) * 1e9))
        d = np.maximum((end - t) * 1e-9, MIN_LEFT_S)
        out.append((t, d, _quintics(p, v, a, np.asarray(goal)[None, :], d)))
    return out


def _rest(t_ns: int, point) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A plan resting at ``point`` (x, y; m) from ``t_ns``."""
    c = np.zeros((1, 6, 2))
    c[0, 0] = point
    return np.array([t_ns], dtype=np.int64), np.array([1.0]), c


def _plans(tr: _Trial, go: list[int], replan_ticks: int, speed: float | list[float]):
    """The person's plans over the trial, in time order (start ns, duration s, coefficients);
    ``speed`` is one mean speed (m/s) or one per reach."""
    speeds = list(speed) if isinstance(speed, (list, tuple)) else [float(speed)] * len(tr.reaches)
    parts = [_rest(tr.t0, tr.tick_pos[0])]
    for j, r in enumerate(tr.reaches):
        if j > 0:  # after the dwell the point rests at the previous goal, from this adoption on
            parts.append(_rest(r.adopt, tr.reaches[j - 1].goal))
        parts.extend(_reach_plans(tr, j, go[j], speeds[j], replan_ticks))
    return _joined(parts)


def _joined(parts) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    starts, durs, coefs = (np.concatenate(x) for x in zip(*parts, strict=True))
    order = np.argsort(starts, kind="stable")
    return starts[order], durs[order], coefs[order]


def _evaluate(plans, t0: int, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The desired point and its velocity at times ``tau`` (ns): the plan in force is the last one
    made at or before tau's tick; after its duration the point rests at its goal."""
    starts, durs, coefs = plans
    tick = t0 + (tau - t0) // DT_NS * DT_NS
    i = np.searchsorted(starts, tick, side="right") - 1
    u = np.clip((tau - starts[i]) * 1e-9, 0.0, durs[i])[:, None]
    c = coefs[i]
    xd = c[:, 0] + u * (c[:, 1] + u * (c[:, 2] + u * (c[:, 3] + u * (c[:, 4] + u * c[:, 5]))))
    vd = c[:, 1] + u * (2 * c[:, 2] + u * (3 * c[:, 3] + u * (4 * c[:, 4] + u * 5 * c[:, 5])))
    return xd, np.where(u < durs[i][:, None], vd, 0.0)


def _desired(
    tr: _Trial, go: list[int], replan_ticks: int, speed: float | list[float], rows: slice = slice(None)
) -> tuple[np.ndarray, np.ndarray]:
    """The desired point and its velocity at the force samples ``rows`` (their command times)."""
    return _evaluate(_plans(tr, go, replan_ticks, speed), tr.t0, tr.tau[rows])


def _bounded(fn, lo: float, hi: float, xatol: float) -> tuple[float, float]:
    """The minimiser of a scalar function on [lo, hi] and its value (Brent's bounded search)."""
    res = minimize_scalar(fn, bounds=(lo, hi), method="bounded", options={"xatol": xatol})
    return float(res.x), float(res.fun)


def _lag(x: np.ndarray, pole: float = LAG_A) -> np.ndarray:
    """The muscle-activation lag (first order, from rest) along axis 0; ``pole`` per sample."""
    return lfilter([1.0 - pole], [1.0, -pole], x, axis=0)


def _regressors(tr: _Trial, xd: np.ndarray, vd: np.ndarray, rows: slice = slice(None)) -> np.ndarray:
    """(N, 2, 3): the unlagged regressors of B_ff, K_h, D_h per axis, at the force samples ``rows``."""
    return np.stack([vd, xd - tr.x[rows], vd - tr.v[rows]], axis=2)


def _solve(phi: np.ndarray, f: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares (B_ff, K_h, D_h) of the lagged regressors on ``f`` over ``mask``; RMS residual."""
    lagged = _lag(phi.reshape(len(phi), 6)).reshape(phi.shape)
    a = lagged[mask].reshape(-1, 3)
    b = f[mask].reshape(-1)
    theta, *_ = np.linalg.lstsq(a, b, rcond=None)
    r = a @ theta - b
    return theta, float(np.sqrt(np.mean(r**2))) if len(r) else math.inf


def _clipped_force(phi: np.ndarray, theta: np.ndarray, fmax: float) -> np.ndarray:
    """The model's lagged force (N, 2) with the command clipped at ``fmax`` (N)."""
    cmd = phi @ theta
    n = np.hypot(cmd[:, 0], cmd[:, 1])
    scale = np.where(n > fmax, fmax / np.maximum(n, 1e-12), 1.0)
    return _lag(cmd * scale[:, None])


def _unclipped_mask(phi: np.ndarray, theta: np.ndarray, fmax: float) -> np.ndarray:
    """Samples the clip does not touch: below ``fmax`` and not within the lag's memory of a clip."""
    n = np.hypot(*(phi @ theta).T)
    hit = (n > fmax).astype(float)
    span = int(FMAX_DROP_S / H_S)
    near = np.convolve(hit, np.ones(span), mode="full")[: len(hit)] > 0
    return ~near


def _score(tr: _Trial, go: list[int], replan_ticks: int, speed, rows: slice = slice(None)) -> float:
    """The force residual's RMS (N) over the force samples ``rows``, the impedance profiled out."""
    xd, vd = _desired(tr, go, replan_ticks, speed, rows)
    mask = tr.mask[rows] if tr.mask is not None else np.ones(len(xd), dtype=bool)
    return _solve(_regressors(tr, xd, vd, rows), tr.f[rows], mask)[1]


def _go_window(tr: _Trial, j: int) -> np.ndarray:
    """Candidate start ticks of reach ``j``: after its adoption, before its switch or reached."""
    r = tr.reaches[j]
    until = r.switch if r.switch >= 0 else (r.reached if r.reached >= 0 else tr.end)
    hi = min(r.adopt + int(GO_MAX_S * 1e9), until - DT_NS)
    return np.arange(r.adopt + DT_NS, max(hi, r.adopt + DT_NS) + 1, DT_NS, dtype=np.int64)


def _plateau_mask(tr: _Trial) -> np.ndarray:
    """A first guess of the samples the force limit leaves alone: the smoothed recorded force
    below 92 % of its peak, and not within the lag's memory of a sample above (a clipped drive
    plateaus at the limit)."""
    k = 25  # ms of smoothing: well under the force's own time scale, over the tremor's noise
    sm = np.vstack([np.convolve(c, np.ones(k) / k, mode="same") for c in tr.f.T]).T
    n = np.hypot(sm[:, 0], sm[:, 1])
    hit = (n > 0.92 * n.max()).astype(float)
    near = np.convolve(hit, np.ones(int(FMAX_DROP_S / H_S)), mode="full")[: len(hit)] > 0
    return ~near


@dataclass
class _Window:
    """Reach ``j``'s own samples, from its adoption to the next, for a fast search of its start
    and speed: times (ns), the tray, the force less the drive carried in from before (N)."""

    tr: _Trial
    j: int
    rows: slice
    stride: int  # ms between the samples kept
    tau: np.ndarray
    x: np.ndarray
    v: np.ndarray
    f: np.ndarray
    mask: np.ndarray
    rest: np.ndarray  # the point the person holds while waiting (m)


def _window(tr: _Trial, j: int, stride: int = 1) -> _Window:
    """Reach ``j``'s samples, every ``stride``-th millisecond (the search's coarser grid)."""
    r = tr.reaches[j]
    hi = tr.reaches[j + 1].adopt if j + 1 < len(tr.reaches) else tr.end + 1
    rows = slice(int(np.searchsorted(tr.tau, r.adopt)), int(np.searchsorted(tr.tau, hi)), stride)
    f = tr.f[rows]
    # the muscle drive at the window's start decays with the lag: take it out of the target
    drive0 = tr.f[max(rows.start - 5, 0) : rows.start + 1].mean(axis=0)
    carried = drive0[None, :] * (LAG_A**stride) ** np.arange(1, len(f) + 1)[:, None]
    rest = np.asarray(tr.reaches[j - 1].goal if j else tr.tick_pos[0], dtype=float)
    mask = tr.mask[rows] if tr.mask is not None else np.ones(len(f), dtype=bool)
    return _Window(tr, j, rows, stride, tr.tau[rows], tr.x[rows], tr.v[rows], f - carried, mask, rest)


def _window_score(w: _Window, g: int, speed: float, replan_ticks: int) -> float:
    """The force residual's RMS (N) on reach ``w.j``'s samples for start tick ``g`` and ``speed``,
    the impedance profiled out (normal equations)."""
    r = w.tr.reaches[w.j]
    plans = _joined([_rest(r.adopt, w.rest), *_reach_plans(w.tr, w.j, g, speed, replan_ticks)])
    xd, vd = _evaluate(plans, w.tr.t0, w.tau)
    lagged = _lag(np.concatenate([vd, xd - w.x, vd - w.v], axis=1), LAG_A**w.stride)
    phi = lagged[w.mask]  # (n, 6): B_ff, K_h, D_h regressors of x then of y, interleaved
    a = np.concatenate([phi[:, 0::2], phi[:, 1::2]])
    b = np.concatenate([w.f[w.mask, 0], w.f[w.mask, 1]])
    if not len(b):
        return math.inf
    theta = np.linalg.solve(a.T @ a + 1e-9 * np.eye(3), a.T @ b)
    return float(np.sqrt(np.mean((a @ theta - b) ** 2)))


def _fit_reach(tr: _Trial, j: int, replan_ticks: int, refine: int = REFINE) -> tuple[int, float, float]:
    """Reach ``j``'s start tick, speed and residual (N) on its own samples: every candidate tick on
    a coarse speed grid (every 10th ms; the score is sharp in the re-planning phase, so every
    tick), then the best few refined in speed (every 4th ms: a start and a speed trade off along a
    valley)."""
    coarse, w = _window(tr, j, 10), _window(tr, j, 4)
    cand = _go_window(tr, j).tolist()
    grid = sorted((_window_score(coarse, g, s, replan_ticks), g, s) for g in cand for s in SPEED_GRID)
    best = (math.inf, cand[0], SPEED_GRID[0])
    for _, g, s0 in grid[:refine]:
        lo, hi = max(0.08, s0 / SPEED_STEP), min(0.9, s0 * SPEED_STEP)
        speed, score = _bounded(lambda x, g=g: _window_score(w, g, x, replan_ticks), lo, hi, 3e-3)
        best = min(best, (score, g, speed))
    return best[1], best[2], best[0]


def _refit_go(tr: _Trial, j: int, stride: int, span: int | None = None) -> int:
    """Reach ``j``'s start tick at the trial's one speed (within ``span`` ticks of the current)."""
    w = _window(tr, j, stride)
    cand = _go_window(tr, j)
    if span is not None:
        cand = cand[np.abs(cand - tr.go[j]) <= span * DT_NS]
    return int(min(cand.tolist(), key=lambda g: _window_score(w, g, tr.speed, tr.replan_ticks)))


def _first_fits(tr: _Trial, suspect: float) -> tuple[int, list[tuple[int, float, float]]]:
    """Each reach's start, speed and residual at the first re-planning interval (ticks) that
    explains the worst-fitted reach down to ``suspect`` (N): at a wrong interval a reach's search
    lands in a wrong valley, so the interval is tried on that reach before the others follow."""
    k = REPLAN_FIRST[0]
    fits = [_fit_reach(tr, j, k) for j in range(len(tr.reaches))]
    worst = int(np.argmax([f[2] for f in fits]))
    if fits[worst][2] <= suspect:
        return k, fits
    tried = {k: fits[worst]}
    for k in REPLAN_FIRST[1:]:
        tried[k] = _fit_reach(tr, worst, k, refine=2)
        if tried[k][2] <= suspect:
            break
    k = min(tried, key=lambda c: tried[c][2])
    if k == REPLAN_FIRST[0]:
        return k, fits
    return k, [tried[k] if j == worst else _fit_reach(tr, j, k) for j in range(len(tr.reaches))]


def _scan_replan(tr: _Trial, speeds: list[float]) -> tuple[int, list[int]]:
    """The re-planning interval (ticks) shared by the trial's reaches: for each candidate, each
    reach's start searched again within one interval of its current one (a start found at another
    interval is off by up to about one), the interval with the least total residual."""
    windows = [_window(tr, j, 4) for j in range(len(tr.reaches))]
    best: tuple[float, int, list[int]] = (math.inf, tr.replan_ticks, list(tr.go))
    for k in REPLAN_TICKS:
        total, starts = 0.0, []
        for j, w in enumerate(windows):
            cand = _go_window(tr, j)
            cand = cand[np.abs(cand - tr.go[j]) <= (k + 1) * DT_NS].tolist() or [tr.go[j]]
            scores = [_window_score(w, g, speeds[j], k) for g in cand]
            i = int(np.argmin(scores))
            total += scores[i] ** 2 * len(w.tau)  # the reaches' squared residuals, summed
            starts.append(int(cand[i]))
        best = min(best, (total, k, starts), key=lambda b: b[0])
    return best[1], best[2]


def _trial_speed(tr: _Trial, near: float) -> float:
    """The trial's one speed (m/s): the median of each reach's best speed within 25 % of ``near``
    at its start (robust to a reach whose timing the force limit or the tremor blurs)."""

    def best(j: int) -> float:
        w = _window(tr, j, 4)
        return _bounded(
            lambda x: _window_score(w, tr.go[j], x, tr.replan_ticks), 0.8 * near, 1.25 * near, 1e-3
        )[0]

    return float(np.median([best(j) for j in range(len(tr.reaches))]))


def _fit_trial(tr: _Trial) -> _Trial:
    """The reach starts, re-planning interval and speed (the force residual's least squares).

    A start shifted by one re-planning interval with a compensating speed fits a reach nearly as
    well (after the first re-plan both plan the same), so each reach's start and speed come first,
    then the starts again at the trial's one speed, which the aliases do not share."""
    tr.mask = _plateau_mask(tr)
    # the residual's floor: tremor (fz shows it, model-free) and sensor noise, per axis
    floor = math.hypot(_tremor(tr.fz)[0], FORCE_NOISE_N)
    tr.replan_ticks, fits = _first_fits(tr, SUSPECT * floor)
    tr.go, speeds = [g for g, _, _ in fits], [s for _, s, _ in fits]
    tr.replan_ticks, tr.go = _scan_replan(tr, speeds)
    tr.speed = _trial_speed(tr, float(np.median(speeds)))
    tr.go = [_refit_go(tr, j, 4) for j in range(len(tr.reaches))]
    tr.replan_ticks = min(REPLAN_TICKS, key=lambda k: _score(tr, tr.go, k, tr.speed))
    tr.speed = _trial_speed(tr, tr.speed)
    tr.go = [_refit_go(tr, j, 1, tr.replan_ticks) for j in range(len(tr.reaches))]
    _fit_impedance(tr)
    if math.isfinite(tr.fmax):  # the clipped samples tell the timing too: search again with the clip
        before = dataclasses.replace(tr, go=list(tr.go))
        _refit_clipped(tr)
        _fit_impedance(tr)
        if _rms(tr.residual) > _rms(before.residual):  # kept only where the whole fit improves
            return before
    return tr


def _rms(r: np.ndarray | None) -> float:
    return float(np.sqrt(np.mean(r**2))) if r is not None and len(r) else math.inf


def _clipped_score(tr: _Trial, go: list[int], speed: float) -> float:
    """The force residual's RMS (N) of the clipped model at the trial's impedance and limit."""
    xd, vd = _desired(tr, go, tr.replan_ticks, speed)
    pred = _clipped_force(_regressors(tr, xd, vd), tr.theta, tr.fmax)
    return float(np.sqrt(np.mean((pred - tr.f) ** 2)))


def _refit_clipped(tr: _Trial) -> None:
    """Reach starts and speed again, scored by the clipped model on every sample (the impedance
    and limit held): a trial that pushes at its limit shows its timing mostly while clipped."""
    for _ in range(1):
        for j in range(len(tr.reaches)):
            cand = _go_window(tr, j)
            cand = cand[np.abs(cand - tr.go[j]) <= tr.replan_ticks * DT_NS].tolist()
            tr.go[j] = int(
                min(cand, key=lambda g: _clipped_score(tr, [*tr.go[:j], g, *tr.go[j + 1 :]], tr.speed))
            )
        tr.speed, _ = _bounded(lambda x: _clipped_score(tr, tr.go, x), 0.85 * tr.speed, 1.15 * tr.speed, 1e-3)


def _fit_impedance(tr: _Trial) -> None:
    """B_ff, K_h, D_h and the force limit at the fitted latents, alternating the clip mask and the
    least squares; the limit is the clip level that best explains the samples the unclipped model
    overshoots (infinite where no clip explains them better)."""
    xd, vd = _desired(tr, tr.go, tr.replan_ticks, tr.speed)
    phi = _regressors(tr, xd, vd)
    mask = tr.mask if tr.mask is not None else np.ones(len(tr.f), dtype=bool)
    fmax = math.inf
    for _ in range(3):
        theta, _ = _solve(phi, tr.f, mask)
        peak = float(np.max(np.hypot(*(phi @ theta).T)))

        def rms(fm: float, theta=theta) -> float:
            return float(np.sqrt(np.mean((_clipped_force(phi, theta, fm) - tr.f) ** 2)))

        res = minimize_scalar(rms, bounds=(1.0, max(peak, 1.5)), method="bounded", options={"xatol": 0.05})
        # a limit only where clipping explains the force clearly better than no limit
        fmax = float(res.x) if res.fun < (1.0 - CLIP_GAIN) * rms(math.inf) else math.inf
        mask = _unclipped_mask(phi, theta, fmax)
        if mask.mean() < 0.3:  # nearly all clipped: keep every sample
            mask = np.ones(len(tr.f), dtype=bool)
    tr.theta, tr.fmax, tr.mask = theta, fmax, mask
    tr.residual = _clipped_force(phi, theta, fmax) - tr.f


def _tremor(fz: np.ndarray) -> tuple[float, float]:
    """``tremor_n`` (N) and ``tremor_tau_s`` (s) from fz's autocovariance: fz's tremor is half the
    planar one, AR(1) with the same time constant; the sensor noise only adds at lag 0."""
    r = fz - fz.mean()
    n = len(r)
    spec = np.fft.rfft(r, 2 * n)
    acov = np.fft.irfft(spec * np.conj(spec))[: TREMOR_LAGS + 1] / n
    k = np.arange(1, TREMOR_LAGS + 1)

    def resid(p: np.ndarray) -> np.ndarray:
        return p[0] * np.exp(-k * H_S / p[1]) - acov[1:]

    res = least_squares(resid, [max(acov[1], 1e-6), 0.05], bounds=([0.0, 0.005], [np.inf, 1.0]))
    s2, tau = res.x
    return 2.0 * math.sqrt(s2), float(tau)


def _per_trial(tr: _Trial) -> dict[str, float]:
    """One trial's parameter values (NaN where the trial does not identify one)."""
    # a reach of a soft or noisy person may start one re-planning interval off (an alias): the median
    delays = [(g - r.adopt) * 1e-9 - 0.5 * DT_NS * 1e-9 for g, r in zip(tr.go, tr.reaches, strict=True)]
    tremor_n, tremor_tau = _tremor(tr.fz)
    b, k, d = (float(v) for v in tr.theta)
    # the speed shows only where some reach's planned duration is above the 0.6 s minimum
    dists = [
        math.dist(tr.tick_pos[(g - tr.t0) // DT_NS], r.decoy or r.goal)
        for g, r in zip(tr.go, tr.reaches, strict=True)
    ]
    speed_seen = any(dd / tr.speed > MIN_DUR_S for dd in dists)
    return {
        "feedforward": b,
        "stiffness": k,
        "damping": d,
        "force_max_n": tr.fmax if math.isfinite(tr.fmax) else math.nan,
        "speed_m_s": tr.speed if speed_seen else math.nan,
        "replan_s": (tr.replan_ticks - 0.5) * DT_NS * 1e-9,
        "delay_s": float(np.median(delays)) / DELAY_FACTOR if delays else math.nan,
        "dwell_s": float(np.mean(tr.dwells)) - 0.5 * DT_NS * 1e-9 if tr.dwells else math.nan,
        "lift_n": float(np.mean(tr.fz)),
        "tremor_n": tremor_n,
        "tremor_tau_s": tremor_tau,
    }


def _heldout(trials: list[_Trial], values: list[dict[str, float]]) -> dict[str, float]:
    """Each trial predicted from the others' means: force RMS (N), dwell and lift errors."""
    force, dwell, lift = [], [], []
    for i, tr in enumerate(trials):
        others = values[:i] + values[i + 1 :]

        def mean(name: str, others=others) -> float:
            v = [o[name] for o in others if math.isfinite(o[name])]
            return float(np.mean(v)) if v else math.nan

        speed = mean("speed_m_s") if math.isfinite(mean("speed_m_s")) else tr.speed
        ticks = int(round(mean("replan_s") / (DT_NS * 1e-9) + 0.5))
        xd, vd = _desired(tr, tr.go, ticks, speed)
        theta = np.array([mean("feedforward"), mean("stiffness"), mean("damping")])
        fmax = mean("force_max_n")
        pred = _clipped_force(_regressors(tr, xd, vd), theta, fmax if math.isfinite(fmax) else math.inf)
        force.append(float(np.sqrt(np.mean(np.sum((pred - tr.f) ** 2, axis=1)))))
        if math.isfinite(values[i]["dwell_s"]) and math.isfinite(mean("dwell_s")):
            dwell.append(abs(values[i]["dwell_s"] - mean("dwell_s")))
        lift.append(abs(values[i]["lift_n"] - mean("lift_n")))
    out = {"heldout_force_rms_n": float(np.mean(force)), "heldout_lift_abs_err_n": float(np.mean(lift))}
    if dwell:
        out["heldout_dwell_abs_err_s"] = float(np.mean(dwell))
    return out


def fit_trials(trials: list[tuple[str, Log]]) -> list[_Trial]:
    """Each trial prepared and fitted (its latents: reach starts, re-planning interval, speed)."""
    return [_fit_trial(_prepare(path, log)) for path, log in trials]


def fit(trials: list[tuple[str, Log]]) -> tuple[dict[str, Estimate], dict[str, float]]:
    """One participant's co-transport style from their trials (``Scenario.fit_partner``)."""
    fitted = fit_trials(trials)
    values = [_per_trial(tr) for tr in fitted]
    names = list(values[0]) if values else []
    params: dict[str, Estimate] = {name: mean_estimate([v[name] for v in values]) for name in names}
    reaches = [r for tr in fitted for r in tr.reaches]
    params["p_change"] = proportion_estimate(sum(r.switch >= 0 for r in reaches), len(reaches))
    params = {k: e for k, e in params.items() if e.n > 0}
    resid = np.concatenate([tr.residual for tr in fitted if tr.residual is not None])
    quality = {
        "residual_rms_n": float(np.sqrt(np.mean(np.sum(resid**2, axis=1)))),
        "trials_fitted": float(len(fitted)),
    }
    if len(fitted) > 1:
        quality |= _heldout(fitted, values)
    return params, quality


__all__ = ["fit", "fit_trials"]
