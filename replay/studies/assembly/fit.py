"""The assembly person fitted to recorded trials (``replay fit-partner LOGS``, scenario ``assembly``).

The recording says, per tick, what the person did (``human/phase``: 0 reaching, 1 working, 2
waiting, 3 finished, 4 before the start), where the hand was seen (``hand/pose``, m, world frame,
with the tracking noise) and, in events, which piece the person started (``work_start``) and
finished (``done``, ``by: human``) and when the robot's photos were taken (``done``, ``by: robot``).
The world logs the person's position one tick late (the hand a state shows is the one the person
chose at the tick before), so the model position of a sample stamped τ is the person's at τ − dt.

Fitted per trial, then per participant (the mean of the per-trial values with its standard error):

- ``reach_s`` (s) and ``curvature`` (m): least squares of the hand's path against the person's own
  path model (``replay.motion.reach_path``: minimum-jerk reaches between rest, pieces and the
  working position ``HAND_OFFSET`` from each piece). A reach's phase run gives its start; its length
  in ticks bounds ``reach_s`` to one tick. A run longer than the shortest is a reach re-chosen on
  the way (the person saw the robot head for the piece): its first leg goes toward the piece, among
  those open, whose path fits best; a run that ends in waiting is a reach given up the same way.
- ``noise_m`` (m): the per-axis RMS of the path fit's residuals (all samples).
- ``slowness_<piece>`` (1): the time worked on a piece over its minimum time. ``work_start`` to
  ``done`` is the work's duration rounded up to the tick; the estimate is that less half a tick.
- ``rank_<piece>`` (0 first): the place of the piece in the preferred order, the permutation most
  consistent with the recorded choices: each choice of a piece is a vote for it over every piece
  still open then (a human-constrained piece only once its photo was certainly known, ``LOOK_S``
  after it), except the piece the robot was then seen heading for (which a watching person skips;
  ``robot_goal`` on the recorded camera a reaction delay late). Pairs no choice ranks (a piece the
  robot always held, WP3 photographed last) leave several orders equally consistent: the one
  nearest the mean order of work is taken, and a piece's standard error is the spread of its place
  over those orders (0: identified; quality ``orders_consistent`` counts them).
- ``reaction_s`` (s): from a wait released by a photo of a human-constrained piece (WP3): a reach
  that starts within 0.3 s of the photo used the sound, a reaction delay later rounded up to the
  tick; the estimate is the middle of that tick interval within the population's 150-250 ms. Only
  trials with such a release count; without one, it is not fitted.
- ``watchfulness`` (1): the proportion of such releases that used the sound (the model uses the
  sound with the watchfulness probability), with its binomial error; not fitted without one.

Not identifiable here (left to the scenario's simulated participant the log's metadata names):
``reaction_s`` and ``watchfulness`` in a participant's trials without a photo-released wait, and the
part of ``watchfulness`` that governs watching the robot's motion (whether a person who did not
avoid the robot was not watching or did not see it heading for the piece cannot be told apart).
The hand's rest position and the start delay are the model's constants (``HAND_REST``,
``START_S``). The assembly station measures no force, so there is no force style to fit.

Quality, per participant: ``residual_rms_m`` (the path fit's residuals), and for each trial left
out in turn, predicted from the others: ``heldout_path_rms_m`` (its hand path drawn with the
others' mean reach duration and curvature on its own phases), ``heldout_work_abs_err_s`` (its
pieces' work durations from the others' slowness) and ``heldout_order_agreement`` (the share of
its choice votes the others' preferred order agrees with).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from replay.log import Log
from replay.motion import reach_path
from replay.partner_fit import Estimate, FitError, mean_estimate, proportion_estimate

from .human import (
    FINISHED,
    HAND_OFFSET,
    HAND_REST,
    HUMAN,
    LOOK_S,
    REACHING,
    WAITING,
    robot_goal,
)

#: s: the population's visual reaction delay (``human.participant``: uniform 150-250 ms, Welford 1980)
REACTION_RANGE = (0.15, 0.25)
#: s: a wait released this soon after a photo used the sound (a reaction delay rounded up to the tick)
HEARD_WITHIN_S = 0.3
EPS = 1e-6


@dataclass(frozen=True)
class Reach:
    """One phase run of reaching: its first sample, its length (samples), the piece it ended at
    (None: given up, the person waited where the hand was), and its kind: ``single``, ``switch``
    (re-chosen after ``n - M`` samples) or ``abort``."""

    i0: int
    n: int
    goal: str | None
    kind: str = "single"


@dataclass(frozen=True)
class Trial:
    """One recorded trial as the fit reads it; times in s from the log's start, positions in m."""

    path: str
    dt: float
    tau: np.ndarray  # sample times (s)
    t_ns: np.ndarray  # the same, ns on the log's clock
    phase: np.ndarray  # human/phase per sample
    hand: np.ndarray  # (N, 3) observed hand
    task: dict
    reaches: tuple[Reach, ...]
    works: tuple[tuple[str, float, float], ...]  # piece, work_start (s), done (s; NaN: not done)
    photos: dict  # piece -> robot's done (s)
    ee_t: np.ndarray  # robot/ee_pose times (s)
    ee: np.ndarray  # (K, 3) camera position (m)


# -- reading a log ------------------------------------------------------------------------------


def _stream(log: Log, path: str, name: str, why: str):
    s = log.streams.get(name)
    if s is None or len(s) < 2:
        raise FitError(path, f"no {name} stream ({why})")
    return s


def task_of(log: Log) -> dict:
    """The station as the log's metadata describes it (``scenario._task``)."""
    from .scenario import _task

    return _task(dict(log.metadata))


def read_trial(path: str, log: Log, upto_s: float = math.inf) -> Trial:
    """The trial's phases, hand, events and camera, up to ``upto_s`` s (inclusive) from its start."""
    hand_s = _stream(log, path, "hand/pose", "the fit needs the hand's path")
    phase_s = _stream(log, path, "human/phase", "the fit needs what the person did per tick")
    t0 = int(log.start_ns or hand_s.t_ns[0])
    tau = (phase_s.t_ns - t0) / 1e9
    keep = tau <= upto_s + EPS
    tau = tau[keep]
    phase = np.rint(phase_s.values[keep, 0]).astype(int)
    idx = np.clip(np.searchsorted(hand_s.t_ns, phase_s.t_ns[keep], side="right") - 1, 0, None)
    hand = np.asarray(hand_s.values[idx, :3], dtype=float)
    dt = float(np.median(np.diff(phase_s.t_ns))) / 1e9
    events = [e for e in log.events if (e.t_ns - t0) / 1e9 <= upto_s + EPS]
    task = task_of(log)
    starts = [((e.t_ns - t0) / 1e9, str(e.data["object"])) for e in events if _human(e, "work_start")]
    dones = {str(e.data["object"]): (e.t_ns - t0) / 1e9 for e in events if _human(e, "done")}
    works = tuple((g, s, dones.get(g, math.nan)) for s, g in starts)
    photos = {
        str(e.data["object"]): (e.t_ns - t0) / 1e9
        for e in events
        if e.kind == "done" and e.data.get("by") == "robot"
    }
    blocked = {round((e.t_ns - t0) / 1e9, 6): str(e.data["object"]) for e in events if _blocked(e)}
    started = {round(s, 6): g for s, g in starts}
    ee_s = log.streams.get("robot/ee_pose")
    ee_t = (ee_s.t_ns - t0) / 1e9 if ee_s is not None else np.zeros(0)
    ee = np.asarray(ee_s.values[:, :3], dtype=float) if ee_s is not None else np.zeros((0, 3))
    reaches = _reaches(tau, phase, started, blocked)
    return Trial(path, dt, tau, phase_s.t_ns[keep], phase, hand, task, reaches, works, photos, ee_t, ee)


def _human(e, kind: str) -> bool:
    return e.kind == kind and e.data.get("by") == "human" and "object" in e.data


def _blocked(e) -> bool:
    return e.kind == "same_piece" and e.data.get("blocked") == "human" and "object" in e.data


def _reaches(tau: np.ndarray, phase: np.ndarray, started: dict, blocked: dict) -> tuple[Reach, ...]:
    """The reaching runs and the piece each ended at: the ``work_start`` (or the human's
    ``same_piece`` wait) stamped at the first sample after the run."""
    out = []
    reaching = np.flatnonzero(phase == REACHING)
    if not len(reaching):
        return ()
    breaks = np.flatnonzero(np.diff(reaching) > 1)
    for lo, hi in zip(np.r_[0, breaks + 1], np.r_[breaks, len(reaching) - 1], strict=True):
        i0, i1 = int(reaching[lo]), int(reaching[hi])
        nxt = round(float(tau[i1 + 1]), 6) if i1 + 1 < len(tau) else None
        goal = started.get(nxt) or blocked.get(nxt) if nxt is not None else None
        if goal is None and i1 + 1 < len(tau) and phase[i1 + 1] == WAITING:
            out.append(Reach(i0, i1 - i0 + 1, None, "abort"))
        else:  # a run cut by the end of what is read keeps goal None, kind single (the hand-over)
            out.append(Reach(i0, i1 - i0 + 1, goal))
    return tuple(out)


def shortest_reach(trials: list[Trial]) -> int:
    """M: the reach's length in ticks (the shortest run that ended at its piece; longer ones were
    re-chosen on the way)."""
    done = [r.n for tr in trials for r in tr.reaches if r.goal is not None and r.i0 + r.n < len(tr.tau)]
    return min(done) if done else 0


def classify(tr: Trial, m: int) -> Trial:
    """The trial with each run's kind from its length against M."""
    out = []
    for r in tr.reaches:
        kind = r.kind
        if r.goal is not None and m and r.n > m:
            kind = "switch"
        out.append(Reach(r.i0, r.n, r.goal, kind))
    return Trial(**{**tr.__dict__, "reaches": tuple(out)})


# -- the person's path --------------------------------------------------------------------------


def work_position(task: dict, piece: str) -> np.ndarray:
    """Where the hand works on ``piece`` (m): the piece plus ``HAND_OFFSET``."""
    return np.asarray(task["objects"][piece], dtype=float) + np.asarray(HAND_OFFSET)


def _open_pieces(tr: Trial, t_s: float) -> list[str]:
    """Pieces the person has not finished by act time ``t_s`` (s)."""
    done = {g for g, _, d in tr.works if d - tr.dt <= t_s + EPS}
    return [g for g in tr.task["objects"] if g not in done]


def _run_path(
    tr: Trial, r: Reach, end: int, pos: np.ndarray, first: str | None, m: int, reach_s: float, curv: float
) -> np.ndarray:
    """The model hand (m) at samples ``r.i0 .. end-1``: the run's reach(es) from ``pos``, then
    holding (working, waiting) or, once finished, going back to rest."""
    a = tr.tau[r.i0 : end] - tr.dt  # act times: a sample shows the tick before's choice
    out = np.empty((len(a), 3))
    k = r.n - m if r.kind == "switch" else r.n if r.kind == "abort" else 0
    if k and first is not None:
        out[:k] = reach_path(a[:k], pos, work_position(tr.task, first), a[0], reach_s, curv)
        pos = out[k - 1]
    elif k:  # an unknown first leg: the hand stayed
        out[:k] = pos
    if r.goal is not None:
        out[k:] = reach_path(a[k:], pos, work_position(tr.task, r.goal), a[k], reach_s, curv)
    else:
        out[k:] = out[k - 1] if k else pos
    fin = np.flatnonzero(tr.phase[r.i0 : end] == FINISHED)
    if len(fin):
        f = int(fin[0])
        hold = out[f - 1] if f else pos
        out[f:] = reach_path(a[f:], hold, np.array(HAND_REST), a[f], reach_s, 0.0)
    return out


def model_path(
    tr: Trial, m: int, reach_s: float, curv: float, firsts: dict[int, str] | None = None
) -> tuple[np.ndarray, dict[int, str]]:
    """The person's hand (N, 3; m) at every sample, and each re-chosen run's first piece (given in
    ``firsts``, else the open piece that fits the run best)."""
    out = np.empty((len(tr.tau), 3))
    first_i = tr.reaches[0].i0 if tr.reaches else len(tr.tau)
    out[:first_i] = HAND_REST
    pos = np.array(HAND_REST)
    chosen: dict[int, str] = {}
    for j, r in enumerate(tr.reaches):
        end = tr.reaches[j + 1].i0 if j + 1 < len(tr.reaches) else len(tr.tau)
        first = None
        if r.kind != "single":
            if firsts is not None and j in firsts:
                first = firsts[j]
            else:
                cands = [g for g in _open_pieces(tr, tr.tau[r.i0] - tr.dt) if g != r.goal]
                first = _best_first(tr, r, end, pos, cands, m, reach_s, curv)
            if first is not None:
                chosen[j] = first
        out[r.i0 : end] = _run_path(tr, r, end, pos, first, m, reach_s, curv)
        pos = out[end - 1]
    return out, chosen


def _best_first(
    tr: Trial, r: Reach, end: int, pos: np.ndarray, cands: list[str], m: int, reach_s: float, curv: float
) -> str | None:
    best, best_sse = None, math.inf
    for g in cands:
        sse = float(np.sum((_run_path(tr, r, end, pos, g, m, reach_s, curv) - tr.hand[r.i0 : end]) ** 2))
        if sse < best_sse:
            best, best_sse = g, sse
    return best


@dataclass(frozen=True)
class PathFit:
    """A trial's fitted reach duration (s), curvature (m), residuals (N, 3; m) and first legs."""

    reach_s: float
    curvature: float
    residuals: np.ndarray
    firsts: dict[int, str]


def fit_path(tr: Trial, m: int) -> PathFit:
    """Least-squares reach duration and curvature of a trial, the duration within its tick bounds
    ((M − 1)·dt, M·dt]; the re-chosen runs' first pieces chosen, then the fit redone."""
    lo, hi = (m - 1) * tr.dt + EPS, m * tr.dt
    x = np.array([0.5 * (lo + hi), 0.0])
    firsts: dict[int, str] = {}
    for _ in range(2):
        _, firsts = model_path(tr, m, x[0], x[1])

        def residual(p: np.ndarray, firsts: dict[int, str] = firsts) -> np.ndarray:
            return (model_path(tr, m, p[0], p[1], firsts)[0] - tr.hand).ravel()

        x = least_squares(residual, x, bounds=([lo, -0.2], [hi, 0.2]), x_scale=[0.01, 0.01]).x
    path, firsts = model_path(tr, m, x[0], x[1], firsts)
    return PathFit(float(x[0]), float(x[1]), path - tr.hand, firsts)


# -- work, choices, reaction ----------------------------------------------------------------------


def work_slowness(tr: Trial) -> dict[str, float]:
    """Per finished piece, the work's duration over its minimum time: ``done`` − ``work_start`` is
    the duration rounded up to the tick, so the estimate is that less half a tick."""
    return {
        g: (d - s - 0.5 * tr.dt) / float(tr.task["min_times"][g]) for g, s, d in tr.works if math.isfinite(d)
    }


def _camera(tr: Trial, t_s: float) -> np.ndarray | None:
    if not len(tr.ee_t) or t_s < tr.ee_t[0]:
        return None
    return np.array([np.interp(t_s, tr.ee_t, tr.ee[:, c]) for c in range(3)])


def robot_heading(tr: Trial, t_s: float, reaction_s: float) -> str:
    """The piece the person saw the robot go for at act time ``t_s`` (``robot_goal`` on the recorded
    camera ``reaction_s`` late, among the pieces whose photo the person may not know of yet), ''
    for none."""
    now, before = _camera(tr, t_s - reaction_s), _camera(tr, t_s - reaction_s - 0.2)
    if now is None or before is None:
        return ""
    pieces = list(tr.task["objects"])
    goals = np.array([tr.task["goal_poses"][g][:3] for g in pieces], dtype=float)
    unknown = [tr.photos.get(g, math.inf) + reaction_s > t_s for g in pieces]
    k = robot_goal(now, before, 0.2, goals, unknown)
    return pieces[k] if k >= 0 else ""


def choices(tr: Trial, m: int, firsts: dict[int, str]) -> list[tuple[float, str, str]]:
    """Each choice of a piece: act time (s), the piece, and the piece it avoided ('' none)."""
    out = []
    for j, r in enumerate(tr.reaches):
        a = float(tr.tau[r.i0] - tr.dt)
        if r.kind in ("switch", "abort") and j in firsts:
            out.append((a, firsts[j], ""))
            if r.kind == "switch" and r.goal is not None:
                out.append((a + (r.n - m) * tr.dt, r.goal, firsts[j]))
        elif r.goal is not None:
            out.append((a, r.goal, ""))
    return out


def votes(tr: Trial, m: int, firsts: dict[int, str], reaction_s: float) -> list[tuple[str, str]]:
    """(preferred, over) pairs the trial's choices show (see the module docstring)."""
    out = []
    for a, g, avoided in choices(tr, m, firsts):
        open_ = _open_pieces(tr, a)
        seen = robot_heading(tr, a, reaction_s)
        for other in open_:
            if other in (g, avoided, seen):
                continue
            if tr.task["constraints"][other] == HUMAN and not tr.photos.get(other, math.inf) + LOOK_S <= a:
                continue  # maybe not yet known to be photographed: not a choice against it
            out.append((g, other))
    return out


def best_order(
    pieces: list[str], pairs: list[tuple[str, str]], fallback: dict[str, float]
) -> tuple[str, ...]:
    """The permutation of ``pieces`` that agrees with the most (preferred, over) pairs; ties go to
    the order of ``fallback`` (mean place of work), then the names."""
    return max(optimal_orders(pieces, pairs), key=lambda perm: _closeness(perm, fallback))


def optimal_orders(pieces: list[str], pairs: list[tuple[str, str]]) -> list[tuple[str, ...]]:
    """Every permutation of ``pieces`` that agrees with the most (preferred, over) pairs, in
    reverse name order (so that ``max`` keeps the first by name among equals)."""
    scored = []
    for perm in itertools.permutations(sorted(pieces)):
        place = {g: i for i, g in enumerate(perm)}
        scored.append((sum(place[a] < place[b] for a, b in pairs), perm))
    top = max(k for k, _ in scored)
    return [perm for k, perm in reversed(scored) if k == top]


def _closeness(perm: tuple[str, ...], fallback: dict[str, float]) -> float:
    return -sum(abs(i - fallback.get(g, 0.0)) for i, g in enumerate(perm))


def released_waits(tr: Trial) -> list[float]:
    """Lags (s) from a human-constrained piece's photo to the act that started the reach to it,
    where the person was waiting (a wait the photo released)."""
    out = []
    for r in tr.reaches:
        goal = r.goal
        if goal is None or r.i0 == 0 or tr.task["constraints"].get(goal) != HUMAN or goal not in tr.photos:
            continue
        if tr.phase[r.i0 - 1] != WAITING:
            continue
        lag = float(tr.tau[r.i0] - tr.dt) - tr.photos[goal]
        if -EPS <= lag <= LOOK_S + tr.dt:
            out.append(lag)
    return out


def reaction_from(lags: list[float], dt: float) -> float:
    """The reaction delay (s) a heard release shows: the middle of (lag − dt, lag] within the
    population's range; NaN without one."""
    heard = [x for x in lags if x <= HEARD_WITHIN_S + EPS]
    if not heard:
        return math.nan
    lo = max(max(x - dt for x in heard), REACTION_RANGE[0])
    hi = min(min(heard), REACTION_RANGE[1])
    return 0.5 * (lo + hi) if lo <= hi else min(heard) - 0.5 * dt


# -- the participant ----------------------------------------------------------------------------


def _rms(r: np.ndarray) -> float:
    return float(np.sqrt(np.mean(r**2))) if r.size else math.nan


def _places(tr: Trial) -> dict[str, float]:
    """Each piece's place (0 first) in the trial's order of work."""
    return {g: float(i) for i, (g, _, _) in enumerate(tr.works)}


def fit(trials: list[tuple[str, Log]]) -> tuple[dict[str, Estimate], dict[str, float]]:
    """One participant's assembly style from their trials (``Scenario.fit_partner``)."""
    parsed = [read_trial(path, log) for path, log in trials]
    for tr in parsed:
        if not tr.works:
            raise FitError(tr.path, "no work_start event by the human (the fit needs the pieces worked on)")
    m = shortest_reach(parsed)
    if m == 0:
        raise FitError(parsed[0].path, "no human/phase reach that ends at a piece (the fit needs one reach)")
    parsed = [classify(tr, m) for tr in parsed]
    paths = [fit_path(tr, m) for tr in parsed]
    params: dict[str, Estimate] = {
        "reach_s": mean_estimate([p.reach_s for p in paths]),
        "curvature": mean_estimate([p.curvature for p in paths]),
        "noise_m": mean_estimate([_rms(p.residuals) for p in paths]),
    }
    slow = [work_slowness(tr) for tr in parsed]
    pieces = list(parsed[0].task["objects"])
    for g in pieces:
        params[f"slowness_{g}"] = mean_estimate([s[g] for s in slow if g in s])
    lags = [released_waits(tr) for tr in parsed]
    reactions = [reaction_from(x, tr.dt) for x, tr in zip(lags, parsed, strict=True)]
    if any(math.isfinite(r) for r in reactions):
        params["reaction_s"] = mean_estimate(reactions)
    all_lags = [x for trial_lags in lags for x in trial_lags]
    if all_lags:
        params["watchfulness"] = proportion_estimate(
            sum(x <= HEARD_WITHIN_S + EPS for x in all_lags), len(all_lags)
        )
    reaction = params["reaction_s"].value if "reaction_s" in params else sum(REACTION_RANGE) / 2
    trial_votes = [votes(tr, m, p.firsts, reaction) for tr, p in zip(parsed, paths, strict=True)]
    places = [_places(tr) for tr in parsed]
    pairs = [v for tv in trial_votes for v in tv]
    order = best_order(pieces, pairs, _mean_places(places, pieces))
    optimal = optimal_orders(pieces, pairs)
    for i, g in enumerate(order):
        # the recorded choices leave a piece's place open where several orders agree with them
        # equally: its spread over those orders is its error (0: identified)
        ranks = [float(perm.index(g)) for perm in optimal]
        params[f"rank_{g}"] = Estimate(float(i), float(np.std(ranks)), len(parsed))
    voted = {frozenset(v) for v in pairs}
    quality = {
        "residual_rms_m": _rms(np.concatenate([p.residuals for p in paths])),
        "trials_fitted": float(len(parsed)),
        "order_pairs_seen": len(voted) / math.comb(len(pieces), 2) if len(pieces) > 1 else 1.0,
        "orders_consistent": float(len(optimal)),
    }
    if len(parsed) > 1:
        quality.update(_held_out(parsed, paths, slow, trial_votes, places, pieces, m))
    return params, quality


def _mean_places(places: list[dict[str, float]], pieces: list[str]) -> dict[str, float]:
    return {
        g: float(np.mean([p[g] for p in places if g in p])) if any(g in p for p in places) else 0.0
        for g in pieces
    }


def _held_out(
    parsed: list[Trial],
    paths: list[PathFit],
    slow: list[dict[str, float]],
    trial_votes: list[list[tuple[str, str]]],
    places: list[dict[str, float]],
    pieces: list[str],
    m: int,
) -> dict[str, float]:
    """Each trial predicted from the others: its path (m, RMS), its work durations (s, mean
    absolute error) and the share of its votes the others' order agrees with."""
    path_err, work_err, agree = [], [], []
    for i, tr in enumerate(parsed):
        others = [j for j in range(len(parsed)) if j != i]
        d = float(np.mean([paths[j].reach_s for j in others]))
        c = float(np.mean([paths[j].curvature for j in others]))
        pred, _ = model_path(tr, m, d, c, paths[i].firsts)
        path_err.append(_rms(np.linalg.norm(pred - tr.hand, axis=1)))
        for g, s in slow[i].items():
            est = [slow[j][g] for j in others if g in slow[j]]
            if est:
                mt = float(tr.task["min_times"][g])
                work_err.append(abs(float(np.mean(est)) - s) * mt)
        order = best_order(
            pieces,
            [v for j in others for v in trial_votes[j]],
            _mean_places([places[j] for j in others], pieces),
        )
        place = {g: k for k, g in enumerate(order)}
        if trial_votes[i]:
            agree.append(float(np.mean([place[a] < place[b] for a, b in trial_votes[i]])))
    out = {"heldout_path_rms_m": float(np.mean(path_err))}
    if work_err:
        out["heldout_work_abs_err_s"] = float(np.mean(work_err))
    if agree:
        out["heldout_order_agreement"] = float(np.mean(agree))
    return out


def person_from(partner: dict[str, float], drawn):
    """The ``Participant`` with the fitted values of ``partner`` (name -> value, as ``replay
    fit-partner`` wrote them) and, for what is not there, the ``drawn`` participant's."""
    from .human import Participant

    order = drawn.order
    ranks = {g: partner[f"rank_{g}"] for g in drawn.order if f"rank_{g}" in partner}
    if len(ranks) == len(drawn.order) and all(math.isfinite(v) for v in ranks.values()):
        order = tuple(sorted(drawn.order, key=lambda g: (ranks[g], g)))
    own = dict(zip(drawn.order, drawn.slowness, strict=True))
    slowness = tuple(_value(partner, f"slowness_{g}", own[g]) for g in order)
    return Participant(
        order,
        _value(partner, "reach_s", drawn.reach_s),
        slowness,
        _value(partner, "curvature", drawn.curvature),
        _value(partner, "noise_m", drawn.noise_m),
        _value(partner, "reaction_s", drawn.reaction_s),
        min(1.0, max(0.0, _value(partner, "watchfulness", drawn.watchfulness))),
    )


def _value(partner: dict[str, float], name: str, default: float) -> float:
    v = partner.get(name)
    return float(v) if v is not None and math.isfinite(float(v)) else float(default)


__all__ = ["fit", "person_from", "read_trial", "Trial", "Reach", "model_path", "work_position"]
