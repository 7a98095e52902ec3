"""The co-manipulation person fitted to recorded trials (``replay fit-partner LOGS``).

The person of ``human.py`` is fitted by replaying it on the recording (teacher forcing): the
model itself (``ComanipHuman``) is called at each control tick (125 Hz) with the recorded box
state (``object/pose``, ``object/twist``; m, m/s, world frame) and the displayed target
(``task/target``), and its planar force is compared with the recorded handle force
(``human/wrench`` fx, fy; N, world frame). Each call's force splits into terms that are linear in
the arm's impedance: the feed-forward through the internal model of the load (``M_HAT_KG`` a +
``B_HAT_NS_M`` v, which the fit does not touch), the posture stiffness ``K`` times (aim − x) at
rest, the movement stiffness ``K·move_fraction`` times (forward-model prediction − x) during a
movement, and the damping ``D`` times the velocity error. So, per trial:

- ``stiffness`` (N/m), ``move_fraction`` and ``damping`` (N·s/m) by linear least squares
  (``numpy.linalg.lstsq``) of the recorded force on those terms, each passed through the
  muscle's first-order lag, with a constant per axis (the handle sensor's offset after taring);
- ``muscle_tau_s`` (s) and ``delay_s`` (s, the visuomotor delay, which sets both what the person
  perceives and when it adopts a displayed target) by a grid search on the residual, the delay
  refined by a parabola through the best grid point and its neighbours; the replay runs at the
  control ticks, so the delay is resolved to about a tick (8 ms);
- ``speed_m_s`` (m/s) by a golden-section search on the same residual (it sets the planned
  movement's duration, hence when the person stops moving and holds);
- ``lift_n`` (N), ``noise_n`` (N) and ``noise_tau_s`` (s) from the handle's vertical force
  ``fz``: its mean is the lift share, and its autocovariance at lags of one sample and more is
  the AR(1) tremor's, ``(noise_n/2)² exp(-lag/noise_tau_s)`` (the model puts half the planar
  tremor on fz; the sensor's white noise only adds to lag 0), fitted by ``least_squares``;
- ``wrist_noise_nm`` (N·m) from the autocovariance of the wrist's own yaw torque ``tz − r_x fy``
  (``r_x`` the handle's lever arm), at lags of one sample and more, with the tremor's time
  constant.

The aim of each movement (the target plus the person's endpoint error, drawn per movement in the
model) is taken from the recording: where the box came to rest in the parking zone of a target
that ended its sub-task (so a held box gives its own aim), else the target itself.

Not identified, left to the population value (the participant draw's centre): ``force_max_n``
(the force limit is never reached with these robots: nothing in the recording shows it),
``aim_error`` (one endpoint error per movement: a few per trial cannot separate it from the
robot's push on a held box) and ``learn_rate`` (the adaptation rate: a trial's compensation is a
fixed function of its trial number, and a few trials hardly move it). The adaptation state of
each trial is the model's own (``adaptation_state`` of the trial number).

Quality, per participant: the force residual's RMS (N) at the fitted values, and each trial left
out in turn predicted from the others' mean parameters: its force RMS (N) under the replay.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import lfilter

from replay.log import Log
from replay.partner_fit import Estimate, FitError, mean_estimate

from .human import (
    B_HAT_NS_M,
    EXPOSURES_PER_TRIAL,
    M_HAT_KG,
    ComanipHuman,
    HumanParams,
    adaptation_state,
)
from .layout import load_layout
from .world import WORKSPACE_MARGIN_M

#: the population values (the centre of ``participant_params``' draw) of what is not fitted, and
#: the starting point of what is
POPULATION = HumanParams(
    delay_s=0.16,
    stiffness=450.0,
    move_fraction=0.375,
    damping=17.5,
    force_max_n=40.0,
    speed_m_s=0.0575,
    aim_error=0.045,
    noise_n=0.65,
    noise_tau_s=0.07,
    lift_n=5.0,
    wrist_noise_nm=0.05,
    muscle_tau_s=0.045,
)
FITTED = (
    "delay_s",
    "stiffness",
    "move_fraction",
    "damping",
    "speed_m_s",
    "noise_n",
    "noise_tau_s",
    "lift_n",
    "wrist_noise_nm",
    "muscle_tau_s",
)
DELAYS_S = np.arange(0.096, 0.2401, 0.008)  # the delay grid (s): the model's range, a tick apart
MUSCLE_TAUS_S = np.arange(0.02, 0.0801, 0.005)  # the muscle-lag grid (s)
COARSE_MUSCLE_TAUS_S = (0.03, 0.045, 0.06)  # ... while the delay and the speed are searched
MIN_REST = 50  # samples at rest a posture stiffness is fitted from (else NaN: not identified)
SPEEDS_M_S = (0.025, 0.11)  # the speeds a first, kinematic estimate is kept within (m/s)
SPEED_SHARES = np.arange(0.8, 1.2001, 0.025)  # the speed grid, shares of the kinematic estimate
FINE_SPEED_SHARES = np.array([0.975, 0.9875, 1.0, 1.0125, 1.025])  # ... of the speed after the delay
MAX_LAG_S = 0.3  # the tremor's autocovariance is fitted over lags up to this (s)
#: a call's force terms: feed-forward (x, y; N), at rest aim − box (x, y; m), moving forward-model
#: prediction − box (x, y; m), the damping's velocity error (x, y; m/s), the aim at rest (x, y; m),
#: moving (1) or at rest (0)
N_TERMS = 11
NEEDED = ("human/wrench", "object/pose", "object/twist", "task/target")


@dataclass(frozen=True)
class Recording:
    """What the fit and the hand-over read from one log: the control ticks (ns), the box (m, m/s),
    the displayed target's index per tick (-1: none), the handle force (fx, fy; N) one sensor
    sample after each tick (the force of the person's call at the tick), the aims, the layout's
    locations, the trial's adaptation state and the full-rate vertical force and wrist torque."""

    path: str
    t_ns: np.ndarray
    x: np.ndarray
    y: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    shown: np.ndarray
    force: np.ndarray
    aims: tuple[tuple[int, int, float, float], ...]
    locations: dict[str, tuple[float, float, float]]
    compensation: float
    fz: np.ndarray
    wrist: np.ndarray
    fast_dt_s: float
    fast_t: np.ndarray
    fast_force: np.ndarray


def _stream(log: Log, path: str, name: str):
    s = log.streams.get(name)
    if s is None or len(s) < 2:
        why = {
            "human/wrench": "the handle force the fit compares the person's force with",
            "object/pose": "the box's position the person is driven by",
            "object/twist": "the box's velocity the person perceives",
            "task/target": "the displayed target the person follows",
        }[name]
        raise FitError(path, f"no {name} stream ({why})")
    return s


def _phase(log: Log) -> str:
    desc = log.metadata.get("scenario_description") or {}
    if desc.get("phase") in ("training", "testing"):
        return str(desc["phase"])
    sid = str(log.metadata.get("scenario_id") or desc.get("scenario_id") or "")
    if sid:
        return "training" if sid.startswith("Tr") else "testing"
    return "training" if str(log.metadata.get("condition", "training")) in ("", "training") else "testing"


def compensation_of(log: Log, learn_rate: float = 1.0) -> float:
    """The adaptation state of the log's trial (the model's: ``adaptation_state`` of the person's
    earlier exposures of the block; ``human_adaptation`` where the log records it)."""
    if "human_adaptation" in log.metadata:
        return float(log.metadata["human_adaptation"])
    phase, trial = _phase(log), int(log.metadata.get("trial", 1) or 1)
    return adaptation_state(EXPOSURES_PER_TRIAL[phase] * (max(1, trial) - 1), learn_rate)


DWELL_S, DWELL_M = 0.5, 0.01  # the box dwells: it stays this close (m) to a point for this long (s)
LEFT_M = 0.05  # a movement is under way once the box is this far from where its target was shown (m)


def _first_dwell(t_ns: np.ndarray, xy: np.ndarray, limits: tuple[float, ...]) -> np.ndarray | None:
    """The mean position (m) of the box's first dwell (``DWELL_M`` for ``DWELL_S``) after it has
    left its starting point by ``LEFT_M``, away from the robot's workspace ``limits`` (x0, x1, y0,
    y1; a box the robot stops there has not come to rest by itself); None without one."""
    dt = float(np.median(np.diff(t_ns))) / 1e9 if len(t_ns) > 1 else 1.0
    w = max(int(round(DWELL_S / dt)), 2)
    if len(xy) <= w:
        return None
    away = np.flatnonzero(np.hypot(*(xy - xy[0]).T) >= LEFT_M)
    if not len(away):
        return None
    windows = np.lib.stride_tricks.sliding_window_view(xy[away[0] :], w, axis=0)  # (m, 2, w)
    spread = np.hypot(*(windows - windows[:, :, :1]).transpose(1, 0, 2)).max(axis=1)
    x0, x1, y0, y1 = limits
    first = windows[:, :, 0]
    inside = (
        (first[:, 0] > x0 + DWELL_M) & (first[:, 0] < x1 - DWELL_M)
        & (first[:, 1] > y0 + DWELL_M) & (first[:, 1] < y1 - DWELL_M)
    )  # fmt: skip
    still = np.flatnonzero((spread <= DWELL_M) & inside)
    return windows[still[0]].mean(axis=1) if len(still) else None


def _aims(log: Log, names: tuple[str, ...], pose) -> tuple[tuple[int, int, float, float], ...]:
    """Per displayed target: (shown at, ns; its index; the primary movement's aim x, y in m). For a
    target the box was parked at (its sub-task ended), the aim is where the box first dwelt after
    it set off (the primary's end: the person then corrects toward the target itself, as the model
    does, when that is off by more than ``CORRECT_M``); else the target itself."""
    shown = [e for e in log.events if e.kind == "target_shown" and str(e.data.get("target")) in names]
    ends = sorted(e.t_ns for e in log.events if e.kind == "subtask_end")
    ws = (log.metadata.get("scenario_description") or {}).get("workspace") or {}
    x0, x1 = ws.get("x_m", (-math.inf, math.inf))
    y0, y1 = ws.get("y_m", (-math.inf, math.inf))
    m = WORKSPACE_MARGIN_M
    limits = (x0 - m, x1 + m, y0 - m, y1 + m)
    out = []
    for i, e in enumerate(shown):
        k = names.index(str(e.data["target"]))
        gx, gy = float(e.data.get("x", math.nan)), float(e.data.get("y", math.nan))
        until = shown[i + 1].t_ns if i + 1 < len(shown) else (log.end_ns or e.t_ns)
        if any(e.t_ns < t <= until for t in ends):
            lo, hi = np.searchsorted(pose.t_ns, [e.t_ns, until])
            rest = _first_dwell(pose.t_ns[lo:hi], np.asarray(pose.values[lo:hi, :2], dtype=float), limits)
            if rest is not None:
                gx, gy = float(rest[0]), float(rest[1])
        out.append((int(e.t_ns), k, gx, gy))
    return tuple(out)


def recording(path: str, log: Log) -> Recording:
    """The recorded inputs and outputs of the person (see ``Recording``); FitError names a missing
    stream."""
    wrench, pose, twist, target = (_stream(log, path, n) for n in NEEDED)
    phase = _phase(log)
    locations = load_layout().locations[phase]
    names = tuple(sorted(locations))
    t = np.asarray(pose.t_ns, dtype=np.int64)
    j = np.clip(np.searchsorted(twist.t_ns, t, side="right") - 1, 0, len(twist) - 1)
    k = np.clip(np.searchsorted(target.t_ns, t, side="right") - 1, 0, len(target) - 1)
    # the force of the person's call at a tick reaches the sensor at its next sample
    w = np.clip(np.searchsorted(wrench.t_ns, t + 1, side="left"), 0, len(wrench) - 1)
    shown = np.nan_to_num(np.asarray(target.values[k, 3], dtype=float), nan=-1.0).astype(np.int64)
    lever = float(
        (log.metadata.get("scenario_description") or {}).get("box", {}).get("handle_offset_m", 0.15)
    )
    wv = np.asarray(wrench.values, dtype=float)
    return Recording(
        path,
        t,
        np.asarray(pose.values[:, 0], dtype=float),
        np.asarray(pose.values[:, 1], dtype=float),
        np.asarray(twist.values[j, 0], dtype=float),
        np.asarray(twist.values[j, 1], dtype=float),
        shown,
        wv[w, :2],
        _aims(log, names, pose),
        locations,
        compensation_of(log),
        wv[:, 2],
        wv[:, 5] - lever * wv[:, 1],
        float(np.median(np.diff(wrench.t_ns))) / 1e9,
        np.asarray(wrench.t_ns, dtype=np.int64),
        wv[:, :2],
    )


class Replayed(ComanipHuman):
    """The model itself driven by a recording: its aims are the recording's (``Recording.aims``)
    rather than drawn, and each call keeps its force's terms (``terms``: the feed-forward, the
    posture-stiffness, movement-stiffness and damping regressors, x then y)."""

    def __init__(self, params: HumanParams, rec: Recording) -> None:
        super().__init__(params, rec.locations, rec.compensation)
        self.aims = rec.aims
        self.terms = [0.0] * N_TERMS
        self.plan_row = [0.0] * 10

    def _aim(self, target: int, t_ns: int, tx: float, ty: float, dist: float) -> tuple[float, float]:
        """The recording's aim: where the box came to rest the last time this target was shown by
        ``t_ns`` (``Recording.aims``), else the target itself."""
        gx, gy = tx, ty
        for t_shown, k, ax, ay in self.aims:
            if t_shown <= t_ns and k == target and ax == ax:
                gx, gy = ax, ay
        return gx, gy

    def _keep(self, moving: bool, *parts: tuple[float, float]) -> None:
        """The planned force's terms (``ComanipHuman._keep``): its regressors, and the plan's row."""
        (bx, by), (ex, ey), (evx, evy), (gx, gy), (x, y), (vx, vy), (a_x, a_y) = parts
        if moving:
            self.terms = [bx, by, 0.0, 0.0, ex, ey, evx, evy, 0.0, 0.0, 1.0]
        else:
            self.terms = [bx, by, gx - x, gy - y, 0.0, 0.0, -vx, -vy, gx, gy, 0.0]
        c = self.compensation
        self.plan_row = [a_x, a_y, self.ax, self.ay, float(moving), gx, gy, c * self.px, c * self.py, 1.0]


def replay(
    params: HumanParams, rec: Recording, until_ns: int | None = None, plans: bool = False
) -> tuple[Replayed, np.ndarray]:
    """The person replayed on the recording's ticks before ``until_ns`` (all: None): the person
    afterwards, and per tick its force's terms (n, 8; see ``Replayed``), or with ``plans`` its
    plan (n, 10: the planned acceleration before and after the call, m/s², moving, the aim, m,
    the compensated partner force, N, and whether it had a target)."""
    from replay.pipelines.base import Context

    human = Replayed(params, rec)
    human.reset(Context({}, {}, np.random.default_rng(0), int(rec.t_ns[1] - rec.t_ns[0])))
    n = len(rec.t_ns) if until_ns is None else int(np.searchsorted(rec.t_ns, until_ns, side="left"))
    out = np.zeros((n, 10 if plans else N_TERMS))
    t, x, y, vx, vy, s = (a[:n].tolist() for a in (rec.t_ns, rec.x, rec.y, rec.vx, rec.vy, rec.shown))
    zeros, none = [0.0] * N_TERMS, [0.0] * 10
    respond = human.respond
    for i in range(n):
        human.terms, human.plan_row = zeros, none
        respond(t[i], x[i], y[i], vx[i], vy[i], s[i])
        out[i] = human.plan_row if plans else human.terms
    return human, out


def box_at(rec: Recording, t_ns: np.ndarray) -> tuple[np.ndarray, ...]:
    """The box's position (m) and velocity (m/s) at times ``t_ns`` between the ticks: the servo
    ramps the velocity linearly to the next tick's over a period (constant acceleration)."""
    k = np.clip(np.searchsorted(rec.t_ns, t_ns, side="right") - 1, 0, len(rec.t_ns) - 1)
    period = np.diff(rec.t_ns, append=rec.t_ns[-1] + 1) / 1e9
    ax = np.append(np.diff(rec.vx), 0.0) / period
    ay = np.append(np.diff(rec.vy), 0.0) / period
    tau = np.maximum(t_ns - rec.t_ns[k], 0) / 1e9
    x = rec.x[k] + rec.vx[k] * tau + 0.5 * ax[k] * tau**2
    y = rec.y[k] + rec.vy[k] * tau + 0.5 * ay[k] * tau**2
    return x, y, rec.vx[k] + ax[k] * tau, rec.vy[k] + ay[k] * tau


def fast_terms(rec: Recording, plan: np.ndarray, delay_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The force's terms (as ``Replayed.terms``) at every handle-sensor sample, from the plan of
    the ticks (``replay(..., plans=True)``; held between ticks) and the box between the ticks as the
    person perceives it ``delay_s`` late (at the sensor's rate, as ``synthesize`` calls it), and the
    recorded force (N) each belongs to: the call a sample before the sample."""
    step = int(np.median(np.diff(rec.fast_t)))
    call = rec.fast_t[1:] - step
    k = np.searchsorted(rec.t_ns, call, side="right") - 1
    keep = k >= 0
    call, k = call[keep], k[keep]
    row = plan[np.minimum(k, len(plan) - 1)]
    keep2 = row[:, 9] > 0
    call, row = call[keep2], row[keep2]
    force = rec.fast_force[1:][keep][keep2]
    d_ns = int(round(delay_s * 1e9))
    seen = np.maximum(call - -(-d_ns // step) * step, rec.fast_t[0])
    x, y, vx, vy = box_at(rec, call)
    sx, sy, svx, svy = box_at(rec, seen)
    d = delay_s
    ex_x, ex_y = sx + svx * d + 0.5 * row[:, 0] * d * d, sy + svy * d + 0.5 * row[:, 1] * d * d
    ev_x, ev_y = svx + row[:, 0] * d, svy + row[:, 1] * d
    moving = row[:, 4] > 0
    out = np.zeros((len(call), N_TERMS))
    out[:, 0] = M_HAT_KG * row[:, 2] + B_HAT_NS_M * ev_x - row[:, 7]
    out[:, 1] = M_HAT_KG * row[:, 3] + B_HAT_NS_M * ev_y - row[:, 8]
    out[:, 2] = np.where(moving, 0.0, row[:, 5] - x)
    out[:, 3] = np.where(moving, 0.0, row[:, 6] - y)
    out[:, 4] = np.where(moving, ex_x - x, 0.0)
    out[:, 5] = np.where(moving, ex_y - y, 0.0)
    out[:, 6] = np.where(moving, ev_x - vx, -vx)
    out[:, 7] = np.where(moving, ev_y - vy, -vy)
    out[:, 8] = np.where(moving, 0.0, row[:, 5])
    out[:, 9] = np.where(moving, 0.0, row[:, 6])
    out[:, 10] = moving
    return out, force


def _lag(a: np.ndarray, tau_s: float, dt_s: float) -> np.ndarray:
    """The muscle's first-order lag (the model's ``fx += g (f − fx)``) along axis 0."""
    g = 1.0 - math.exp(-dt_s / tau_s)
    return lfilter([g], [1.0, g - 1.0], a, axis=0)


@dataclass(frozen=True)
class _ForceFit:
    """An impedance fit: posture stiffness (N/m; NaN without enough rest), movement share,
    damping (N·s/m), muscle lag (s), residual sum (N²), samples, movement stiffness (N/m) and
    samples at rest."""

    stiffness: float
    move_fraction: float
    damping: float
    muscle_tau_s: float
    rss: float
    n: int
    movement_stiffness: float = math.nan
    n_rest: int = 0


def _whiten(a: np.ndarray, rho: float) -> np.ndarray:
    """``a[i] − rho a[i−1]`` along axis 0 (the first row dropped): the AR(1) tremor's innovations."""
    return a[1:] - rho * a[:-1]


def _design(terms: np.ndarray, fit_aims: bool = True) -> tuple[np.ndarray, np.ndarray, int]:
    """The regression's columns per axis, before the lag: x rows (n, c) and y rows (n, c), and the
    number of rest phases. Columns: the posture stiffness's term at rest (with ``fit_aims`` −box,
    and one column per rest phase and axis for stiffness × aim: the aims are fitted with it, as
    the recording gives them only roughly; else aim − box with the recording's aims), the
    movement stiffness's and the damping's terms, and an offset per axis."""
    rest = terms[:, 10] == 0
    aims = terms[rest][:, 8:10]
    keys, group = np.unique(aims, axis=0, return_inverse=True) if fit_aims and len(aims) else ((), [])
    g = np.full(len(terms), -1)
    if len(keys):
        g[rest] = np.asarray(group).reshape(-1)
    k = len(keys)
    cols = 3 + 2 * k + 2
    ax, ay = np.zeros((len(terms), cols)), np.zeros((len(terms), cols))
    shift = (terms[:, 8], terms[:, 9]) if fit_aims else (0.0, 0.0)
    ax[:, 0] = np.where(rest, terms[:, 2] - shift[0], 0.0)
    ay[:, 0] = np.where(rest, terms[:, 3] - shift[1], 0.0)
    for j in range(k):
        ax[:, 1 + j] = g == j
        ay[:, 1 + k + j] = g == j
    ax[:, 1 + 2 * k], ay[:, 1 + 2 * k] = terms[:, 4], terms[:, 5]
    ax[:, 2 + 2 * k], ay[:, 2 + 2 * k] = terms[:, 6], terms[:, 7]
    ax[:, 3 + 2 * k], ay[:, 4 + 2 * k] = 1.0, 1.0
    return ax, ay, k


def _impedance(
    terms: np.ndarray,
    force: np.ndarray,
    dt_s: float,
    noise_tau_s: float,
    taus=MUSCLE_TAUS_S,
    aims: bool = True,
) -> _ForceFit:
    """Least squares of the recorded force on the lagged terms, for each muscle lag of ``taus``:
    the best lag's stiffness (N/m), movement share, damping (N·s/m) and residual sum (N²).

    The tremor is an AR(1) force that also moves the box, so it correlates with the motion the
    impedance answers to: both sides are quasi-differenced with the tremor's coefficient per
    sample (Cochrane-Orcutt), leaving its innovations, which the box has not yet felt."""
    rho = math.exp(-dt_s / noise_tau_s)
    active = np.any(terms[:, :8] != 0.0, axis=1)
    active = active[1:] & active[:-1]
    m = int(active.sum())
    best = _ForceFit(math.nan, math.nan, math.nan, math.nan, math.inf, m)
    if m < 20:
        return best
    fw = _whiten(force, rho)[active]
    dx, dy, k = _design(terms, aims)
    rest = int(np.sum(terms[1:][active, 10] == 0))
    for tau in taus:
        lagged = _whiten(_lag(terms[:, :2], float(tau), dt_s), rho)[active]
        a = np.concatenate(
            [
                _whiten(_lag(dx, float(tau), dt_s), rho)[active],
                _whiten(_lag(dy, float(tau), dt_s), rho)[active],
            ]
        )
        b = np.concatenate([fw[:, 0] - lagged[:, 0], fw[:, 1] - lagged[:, 1]])
        ata, atb = a.T @ a, a.T @ b  # the normal equations: a few columns, many rows
        try:
            coef = np.linalg.solve(ata, atb)
        except np.linalg.LinAlgError:
            coef = np.linalg.lstsq(a, b, rcond=None)[0]
        rss = float(b @ b - 2 * coef @ atb + coef @ ata @ coef)
        if rss < best.rss:
            kr, km, d = float(coef[0]), float(coef[1 + 2 * k]), float(coef[2 + 2 * k])
            if rest < MIN_REST or kr <= 0:  # the posture stiffness shows only at rest
                kr = math.nan
            best = _ForceFit(kr, km / kr, d, float(tau), rss, m, km, rest)
    return best


STIFFNESS_RANGE = (50.0, 3000.0)  # N/m: a posture stiffness outside is taken as not identified


def _posture_identified(f: _ForceFit) -> bool:
    """Whether the fit tells the posture stiffness (and so the movement share): enough rest, a
    stiffness within ``STIFFNESS_RANGE`` and a share in (0, 2)."""
    lo, hi = STIFFNESS_RANGE
    return math.isfinite(f.stiffness) and lo <= f.stiffness <= hi and 0.0 < f.move_fraction < 2.0


def _with(params: HumanParams, f: _ForceFit) -> HumanParams:
    """``params`` with an impedance fit's values put in where it identified them (the search goes
    on from the others' current values)."""
    out = replace(params, muscle_tau_s=f.muscle_tau_s) if math.isfinite(f.muscle_tau_s) else params
    if _posture_identified(f):
        out = replace(out, stiffness=f.stiffness, move_fraction=f.move_fraction)
    elif f.movement_stiffness > 0:
        out = replace(out, move_fraction=min(f.movement_stiffness / out.stiffness, 2.0))
    if f.damping > 0:
        out = replace(out, damping=f.damping)
    return out


def _force_fit(params: HumanParams, rec: Recording) -> tuple[HumanParams, _ForceFit]:
    """The impedance and muscle lag at ``params``' timing, and the params with them put in."""
    _, terms = replay(params, rec)
    dt = float(np.median(np.diff(rec.t_ns))) / 1e9
    f = _impedance(terms, rec.force, dt, params.noise_tau_s, COARSE_MUSCLE_TAUS_S, aims=False)
    return _with(params, f), f


def _delay(params: HumanParams, rec: Recording) -> tuple[HumanParams, _ForceFit]:
    """The delay on its grid, coarse (two ticks apart) then its best point's neighbours (and the
    impedance at each), refined by a parabola through the best point's residual and its neighbours'."""
    fits: dict[float, tuple[HumanParams, _ForceFit]] = {}

    def at(d: float) -> float:
        if d not in fits:
            fits[d] = _force_fit(replace(params, delay_s=d), rec)
        return fits[d][1].rss

    step = float(DELAYS_S[1] - DELAYS_S[0])
    coarse = [float(d) for d in DELAYS_S[::2]]
    best = min(coarse, key=at)
    for d in (best - step, best + step):
        if DELAYS_S[0] - 1e-9 <= d <= DELAYS_S[-1] + 1e-9:
            at(d)
    grid = sorted(fits)
    i = int(np.argmin([fits[d][1].rss for d in grid]))
    p, f = fits[grid[i]]
    if (
        0 < i < len(grid) - 1
        and abs(grid[i + 1] - grid[i] - step) < 1e-9
        and abs(grid[i] - grid[i - 1] - step) < 1e-9
    ):
        r0, r1, r2 = (fits[grid[j]][1].rss for j in (i - 1, i, i + 1))
        den = r0 - 2 * r1 + r2
        if den > 0:  # the vertex of the parabola through the three residuals
            p = replace(p, delay_s=grid[i] + 0.5 * step * (r0 - r2) / den)
    return p, f


def _min_jerk(s: np.ndarray) -> np.ndarray:
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s * s)


def kinematic_speed(rec: Recording) -> float:
    """A first speed (m/s): per displayed target the box is carried to its aim from where it was
    (at least ``LEFT_M`` away), its progress along that line fitted by least squares with a
    minimum-jerk profile (onset and duration); the median over targets of distance / duration
    (NaN without one). With a passive robot the box follows the person's plan; a robot that helps
    or resists biases it, which the residual search after it corrects."""
    t = (rec.t_ns - rec.t_ns[0]) / 1e9
    out = []
    for i, (t_shown, _, gx, gy) in enumerate(rec.aims):
        until = rec.aims[i + 1][0] if i + 1 < len(rec.aims) else int(rec.t_ns[-1]) + 1
        m = (rec.t_ns >= t_shown) & (rec.t_ns < until)
        if m.sum() < 50 or not math.isfinite(gx):
            continue
        x0 = np.array([rec.x[m][0], rec.y[m][0]])
        dist = float(np.hypot(gx - x0[0], gy - x0[1]))
        if dist < LEFT_M:
            continue
        u = (np.array([gx, gy]) - x0) / dist
        progress = (np.stack([rec.x[m], rec.y[m]], axis=1) - x0) @ u / dist
        tt = t[m] - t[m][0]
        fit = least_squares(
            lambda q, tt=tt, progress=progress: _min_jerk((tt - q[0]) / q[1]) - progress,
            [0.2, dist / POPULATION.speed_m_s],
            bounds=([0.0, 0.3], [2.0, 60.0]),
        )
        out.append(dist / float(fit.x[1]))
    return float(np.median(out)) if out else math.nan


def _speed(params: HumanParams, rec: Recording, shares: np.ndarray) -> tuple[HumanParams, _ForceFit]:
    """The speed (m/s) among ``params.speed_m_s`` × ``shares`` with the least force residual (a
    grid: the residual has a narrow valley where the planned movements end when the box's do)."""
    fits = [_force_fit(replace(params, speed_m_s=float(params.speed_m_s * k)), rec) for k in shares]
    return min(fits, key=lambda pf: pf[1].rss)


def _autocov(v: np.ndarray, lags: int) -> np.ndarray:
    """The autocovariance of ``v`` at lags 0..lags (samples), by FFT."""
    v = v - v.mean()
    n = len(v)
    f = np.fft.rfft(v, 2 * n)
    c = np.fft.irfft(f * np.conj(f))[: lags + 1]
    return c / (n - np.arange(lags + 1))


def _tremor(rec: Recording) -> tuple[float, float, float, float]:
    """The lift (N), the planar tremor's std (N) and time constant (s), and the wrist's (N·m)."""
    dt = rec.fast_dt_s
    lags = max(3, int(MAX_LAG_S / dt))
    c = _autocov(rec.fz, lags)
    k = np.arange(1, lags + 1) * dt

    def res(q: np.ndarray) -> np.ndarray:
        return (q[0] ** 2 * np.exp(-k / q[1]) - c[1:]) / max(c[1], 1e-9)

    q = least_squares(res, [math.sqrt(max(c[1], 1e-6)), 0.07], bounds=([0.0, 0.005], [10.0, 1.0])).x
    amp, tau = float(q[0]), float(q[1])
    w = _autocov(rec.wrist, lags)[1:]
    basis = np.exp(-k / tau)
    wrist2 = float(np.dot(basis, w) / np.dot(basis, basis))
    return float(rec.fz.mean()), 2.0 * amp, tau, math.sqrt(max(wrist2, 0.0))


FINE_DELAYS_S = (-0.004, 0.0, 0.004)  # the delay's refinement at the sensor's rate (s)


def _fast_fit(params: HumanParams, rec: Recording) -> tuple[HumanParams, _ForceFit]:
    """The perception delay, the impedance and the muscle lag again at the handle sensor's rate
    (the model's own 1 kHz where ``synthesize`` made the log), the box between the ticks rebuilt
    from the servo's ramp: the stiffness answers to millimetres that the ticks alone blur, and to
    the delay within a tick. The plan stays the ticks' replay at ``params``' delay."""
    _, plan = replay(params, rec, plans=True)
    tau = (params.muscle_tau_s,)
    rss = []
    for dd in FINE_DELAYS_S:
        terms, force = fast_terms(rec, plan, params.delay_s + dd)
        rss.append(_impedance(terms, force, rec.fast_dt_s, params.noise_tau_s, tau).rss)
    r0, r1, r2 = rss
    den = r0 - 2 * r1 + r2
    step = FINE_DELAYS_S[2] - FINE_DELAYS_S[1]
    # the parabola's vertex through the three residuals (within the scan), else the best of them
    shift = 0.5 * step * (r0 - r2) / den if den > 0 else FINE_DELAYS_S[int(np.argmin(rss))]
    best_d = params.delay_s + float(np.clip(shift, FINE_DELAYS_S[0], FINE_DELAYS_S[-1]))
    terms, force = fast_terms(rec, plan, best_d)
    taus = params.muscle_tau_s + np.array([-0.01, -0.005, 0.0, 0.005, 0.01])
    f = _impedance(terms, force, rec.fast_dt_s, params.noise_tau_s, taus[taus > 0.005])
    return _with(replace(params, delay_s=best_d), f), f


def fit_trial(rec: Recording) -> tuple[dict[str, float], float]:
    """One trial's fitted values (name -> value; NaN where the trial cannot tell: the posture
    stiffness and the movement share need the person at rest, the damping a positive fit) and its
    force residual RMS (N per axis: the tremor's innovations at the sensor's rate, and the misfit)."""
    lift, noise, noise_tau, wrist = _tremor(rec)
    p = replace(POPULATION, lift_n=lift, noise_n=noise, noise_tau_s=noise_tau, wrist_noise_nm=wrist)
    # the speed sets when a movement ends, and the delay's residual is only sharp at the right
    # speed: the speed from the kinematics, refined on a grid; the delay; the speed again
    v0 = kinematic_speed(rec)
    if math.isfinite(v0):
        p = replace(p, speed_m_s=float(np.clip(v0, *SPEEDS_M_S)))
    p, _ = _speed(p, rec, SPEED_SHARES)
    p, _ = _delay(p, rec)
    p, _ = _speed(p, rec, FINE_SPEED_SHARES)
    p, f = _fast_fit(p, rec)
    values = {name: float(getattr(p, name)) for name in FITTED}
    values["movement_stiffness"] = f.movement_stiffness if f.movement_stiffness > 0 else math.nan
    if not _posture_identified(f):
        values["stiffness"] = values["move_fraction"] = math.nan
    if not f.damping > 0:
        values["damping"] = math.nan
    return values, math.sqrt(f.rss / max(2 * f.n, 1))


def params_from(values: dict[str, float], base: HumanParams = POPULATION) -> HumanParams:
    """A person from fitted values (name -> value, as ``fit`` or a partner file gives them): the
    finite ones put into ``base``; a movement stiffness without a posture one sets the movement
    share against ``base``'s posture stiffness."""
    known = {
        n: float(v)
        for n, v in values.items()
        if n in HumanParams.__dataclass_fields__ and math.isfinite(float(v))
    }
    p = replace(base, **known)
    km = float(values.get("movement_stiffness", math.nan))
    if math.isfinite(km) and km > 0 and "move_fraction" not in known:
        p = replace(p, move_fraction=min(km / p.stiffness, 2.0))
    return p


def force_rms(params: HumanParams, rec: Recording) -> float:
    """The RMS (N) of the recorded planar force against the person ``params`` replayed on the
    recording, at the ticks (with a per-axis offset fitted, as the sensor's taring leaves one; the
    tremor is in it)."""
    _, terms = replay(params, rec)
    active = np.any(terms[:, :8] != 0.0, axis=1)
    if not active.any():
        return math.nan
    k = np.where(terms[:, 10:11] > 0, params.stiffness * params.move_fraction, params.stiffness)
    f = terms[:, 0:2] + k * (terms[:, 2:4] + terms[:, 4:6]) + params.damping * terms[:, 6:8]
    dt = float(np.median(np.diff(rec.t_ns))) / 1e9
    r = (rec.force - _lag(f, params.muscle_tau_s, dt))[active]
    r -= r.mean(axis=0)
    return float(np.sqrt(np.mean(r**2)))


def fit(trials: list[tuple[str, Log]]) -> tuple[dict[str, Estimate], dict[str, float]]:
    """One participant's co-manipulation style from their trials (``Scenario.fit_partner``)."""
    recs = [recording(path, log) for path, log in trials]
    fitted = [fit_trial(r) for r in recs]
    names = (*FITTED, "movement_stiffness")
    params = {name: mean_estimate([v[name] for v, _ in fitted]) for name in names}
    params = {name: e for name, e in params.items() if e.n > 0}
    quality = {
        "residual_force_rms_n": float(np.sqrt(np.mean([r**2 for _, r in fitted]))),
        "trials_fitted": float(len(fitted)),
    }
    if len(recs) > 1:  # each trial predicted from the others' mean parameters
        errs = []
        for i, rec in enumerate(recs):
            others = [v for j, (v, _) in enumerate(fitted) if j != i]
            mean = {n: mean_estimate([o[n] for o in others]).value for n in names}
            errs.append(force_rms(params_from(mean), rec))
        quality["heldout_force_rms_n"] = float(np.mean(errs))
    return params, quality


__all__ = [
    "FITTED",
    "POPULATION",
    "Recording",
    "Replayed",
    "fit",
    "fit_trial",
    "force_rms",
    "params_from",
    "recording",
    "replay",
]
