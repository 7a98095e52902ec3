"""An assembly log continued in closed loop from a tick (``replay run LOG --closed-loop --from S``).

**The station at the tick** (``WorldState``), from the log up to and including the tick:

- the robot's joints: the home configuration driven through the recorded ``robot/cmd_twist``
  exactly as the world drives it (damped least squares, the same floating-point steps), so the
  camera (``robot/ee_pose``, m, world frame) carries on from where it was; where that does not land
  on the recorded camera (within 1 mm; a log without commands, a recorded station), the joints
  follow the recorded camera pose from home a tick at a time (damped least squares);
- which photos and tasks are done (the ``done`` events), who works on or waits at which piece
  (``work_start`` / ``done``, ``same_piece``), the camera's hover toward its photo (the trailing run
  of ``robot/activity`` = 2, one tick each), the phase and activity, and the events so far.

**The person** (``AssemblyHuman`` with a ``Resume``): the pieces finished, the piece worked on (its
work started at the ``work_start`` tick, its duration the participant's), or the reach under way.
A reach under way is continued, not restarted: its target is the open piece whose path (the
participant's reach duration and curvature from the hand's position before the reach) fits the
hand's samples of the reach best, weighed with the preferred order (the first open piece of the
order is the likely one), including a reach re-chosen on the way; the hand goes on from the path's
position, so position and speed carry on. What the person knows of the photos is rebuilt the way
the person perceives them: each photo is seen when the station shows it; a wait the photo released
says whether the sound was used, otherwise that is drawn with the participant's watchfulness and
the camera's recorded departure gives when it was noticed. The camera the person saw (a second of
it, a reaction delay late) is the recorded one.

Parameters: the fitted ones (``replay fit-partner``; ``fit.person_from``), the rest, or all without
a partner file, from the simulated participant the log's metadata names.

**Not handed over**: the person's later choices (they follow the model from the tick on: the
preferred order, watching the robot); whether the person watches at a choice under way, or used
the sound for a photo no wait shows, is drawn from ``seed``. Hand positions are the model's (the
recorded samples carry the tracking noise), so the hand the first re-simulated tick shows is the
fitted path's, not the noisy sample.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import pinocchio as pin

from replay.handover import HandOver
from replay.log import Event, Log
from replay.partner_fit import FitError
from replay.pipelines.assembly import HOVER_M, HOVER_RAD

from .fit import Reach, Trial, classify, model_path, person_from, read_trial, released_waits, work_position
from .human import (
    AT_PIECE_M,
    BEFORE_START,
    COMMIT,
    FINISHED,
    HAND_REST,
    HUMAN,
    LOOK_S,
    REACHING,
    START_S,
    WAITING,
    WORKING,
    AssemblyHuman,
    Participant,
    Resume,
)
from .scenario import (
    AssemblyWorld,
    WorldState,
    _home_q,
    closed_loop_setup,
    follow_twist,
    kinematics,
    quat_angle,
)

#: m: the camera the commands drive to is the recorded one within this (else the joints are solved)
CAMERA_TOL_M = 1e-3
#: the prior of a reach's target: the first open piece of the preferred order (the rest share 1 − it)
P_PREFERRED = 0.8
#: the prior of a reach re-chosen on the way, shared among its possible ticks (ours)
P_SWITCH = 0.2
SEEN_S = 1.6  # s of the camera the person remembers (``human._Delayed`` keeps 16 ticks at 10 Hz)


# -- the robot ------------------------------------------------------------------------------------


def _joints(log: Log, t_ns: int, dt_ns: int) -> np.ndarray:
    """The joint angles (rad) at ``t_ns``: the recorded commands before it followed from home."""
    q = np.array(_home_q())
    ee, jac = kinematics(q)
    cmd = log.streams.get("robot/cmd_twist")
    if cmd is not None and len(cmd):
        dt_s = dt_ns / 1e9
        for twist in cmd.values[cmd.t_ns < t_ns]:
            if np.any(twist):  # as ``AssemblyWorld.step``: an idle robot stays put
                q = follow_twist(q, np.asarray(twist, dtype=float), dt_s, jac)
                ee, jac = kinematics(q)
    rec = log.streams.get("robot/ee_pose")
    if rec is None or not len(rec):
        return q
    i = max(int(np.searchsorted(rec.t_ns, t_ns, side="right")) - 1, 0)
    target = np.asarray(rec.values[i], dtype=float)
    if np.linalg.norm(ee[:3] - target[:3]) <= CAMERA_TOL_M:
        return q
    # follow the recorded camera from home, a tick at a time: each solve starts next to its answer
    # (solved at once from home, the arm can stall against a joint limit)
    q = np.array(_home_q())
    for pose in rec.values[: i + 1]:
        q = _solve(q, np.asarray(pose, dtype=float), iterations=20)
    return _solve(q, target)


def _solve(q: np.ndarray, target: np.ndarray, iterations: int = 100) -> np.ndarray:
    """Joint angles whose camera is at ``target`` (x y z qx qy qz qw, world), by damped least squares
    from ``q`` (position m, orientation rad as the world's twist)."""
    goal_r = pin.Quaternion(target[6], target[3], target[4], target[5]).toRotationMatrix()
    for _ in range(iterations):
        ee, _ = kinematics(q)
        cur_r = pin.Quaternion(ee[6], ee[3], ee[4], ee[5]).toRotationMatrix()
        err = np.concatenate([target[:3] - ee[:3], pin.log3(goal_r @ cur_r.T)])
        if np.linalg.norm(err) < 1e-6:
            break
        q = follow_twist(q, err, 1.0)
    return q


# -- the person -----------------------------------------------------------------------------------


def _sse(path: np.ndarray, hand: np.ndarray) -> float:
    return float(np.sum((path - hand) ** 2))


def _available(tr: Trial, a: float, done: set[str]) -> list[str]:
    """Pieces open at act time ``a`` (s from the start): not done, a human-constrained one only once
    photographed."""
    return [
        g
        for g in tr.task["objects"]
        if g not in done and (tr.task["constraints"][g] != HUMAN or tr.photos.get(g, math.inf) <= a)
    ]


def _log_prior(g: str, preferred: list[str]) -> float:
    if not preferred or g == preferred[0]:
        return math.log(P_PREFERRED)
    return math.log((1 - P_PREFERRED) / max(len(preferred) - 1, 1))


def _reach_under_way(
    tr: Trial, r: Reach, pos0: np.ndarray, person: Participant, done: set[str]
) -> tuple[str, np.ndarray, int, bool, np.ndarray]:
    """The reach the hand is on at the last sample: (target, the leg's start position (m), the
    leg's first sample, re-chosen, the model hand at the run's samples) that fits the samples best,
    weighed with the preferred order."""
    a0 = float(tr.tau[r.i0] - tr.dt)
    order_open = [g for g in person.order if g in _available(tr, a0, done)]
    cands = order_open or [g for g in tr.task["objects"] if g not in done]
    hand = tr.hand[r.i0 : r.i0 + r.n]
    sigma2 = max(person.noise_m, 1e-4) ** 2
    m = max(int(math.ceil(person.reach_s / tr.dt - 1e-9)), 1)
    best, best_score = None, -math.inf
    d, c = person.reach_s, person.curvature
    if r.n <= m:
        for g in cands:
            path = _leg(tr, r.i0, r.n, pos0, g, d, c)
            score = -_sse(path, hand) / (2 * sigma2) + _log_prior(g, order_open)
            if score > best_score:
                best, best_score = (g, pos0, r.i0, False, path), score
    commit = [k for k in range(1, r.n) if k * tr.dt < COMMIT * d and r.n - k <= m]
    for k in commit:
        for g1 in cands:
            first = _leg(tr, r.i0, k, pos0, g1, d, c)
            for g2 in [g for g in cands if g != g1]:
                second = _leg(tr, r.i0 + k, r.n - k, first[-1], g2, d, c)
                path = np.concatenate([first, second])
                prior = _log_prior(g1, order_open) + math.log(P_SWITCH / len(commit))
                prior += _log_prior(g2, [g for g in order_open if g != g1])
                score = -_sse(path, hand) / (2 * sigma2) + prior
                if score > best_score:
                    best, best_score = (g2, first[-1], r.i0 + k, True, path), score
    if best is None:  # no hypothesis fits the run's length: the likeliest single reach
        g = cands[0]
        path = _leg(tr, r.i0, r.n, pos0, g, d, c)
        best = (g, pos0, r.i0, False, path)
    return best


def _leg(tr: Trial, i0: int, n: int, start: np.ndarray, piece: str, d: float, c: float) -> np.ndarray:
    """The model hand at samples i0 .. i0+n-1 of a reach toward ``piece`` that starts at act time
    of sample i0 (m)."""
    from replay.motion import reach_path

    a = tr.tau[i0 : i0 + n] - tr.dt
    return reach_path(a, start, work_position(tr.task, piece), float(a[0]), d, c)


def _abs_act(tr: Trial, i: int, dt_ns: int) -> float:
    """Sample ``i``'s act time on the run's clock (s): the tick before it, as the person sees it."""
    return (int(tr.t_ns[i]) - dt_ns) / 1e9


def _photos(
    tr: Trial, person: Participant, rng: np.random.Generator, start_s: float, t_last: float
) -> tuple[tuple[float, ...], tuple[float, ...], tuple[bool, ...]]:
    """(photo_at, known_at, heard) per piece, on the run's clock (s): a photo seen by the act at
    ``t_last`` (s from the start) or before; the sound used as a released wait shows, else drawn;
    an unheard photo known when the recorded camera is seen to leave it, or ``LOOK_S`` after it."""
    pieces = list(tr.task["objects"])
    photo_at, known_at, heard = [math.nan] * len(pieces), [math.nan] * len(pieces), [False] * len(pieces)
    chosen_at = {r.goal: float(tr.tau[r.i0] - tr.dt) for r in tr.reaches if r.goal is not None}
    lags = dict(zip([r.goal for r in tr.reaches if _is_release(tr, r)], released_waits(tr), strict=False))
    for k, g in enumerate(pieces):
        p = tr.photos.get(g)
        if p is None or p > t_last + 1e-9:
            continue
        photo_at[k] = start_s + p
        if g in lags:
            heard[k] = lags[g] <= 0.3 + 1e-6
            known = p + person.reaction_s if heard[k] else chosen_at[g]
        else:
            heard[k] = bool(rng.random() < person.watchfulness)
            known = p + person.reaction_s if heard[k] else _noticed(tr, g, p, person.reaction_s, t_last)
        if g in chosen_at and chosen_at[g] >= p:
            known = min(known, chosen_at[g])  # the person chose it: they knew by then
        known_at[k] = start_s + known
    return tuple(photo_at), tuple(known_at), tuple(heard)


def _is_release(tr: Trial, r: Reach) -> bool:
    """Whether ``released_waits`` counts this run (kept in step with it)."""
    g = r.goal
    if g is None or r.i0 == 0 or tr.task["constraints"].get(g) != HUMAN or g not in tr.photos:
        return False
    if tr.phase[r.i0 - 1] != WAITING:
        return False
    lag = float(tr.tau[r.i0] - tr.dt) - tr.photos[g]
    return -1e-6 <= lag <= LOOK_S + tr.dt


def _noticed(tr: Trial, piece: str, photo: float, reaction: float, t_last: float) -> float:
    """When (s from the start) a person who did not use the sound notices the photo: the first act
    at which the camera, seen ``reaction`` late, is off the piece after it; at the latest ``LOOK_S``."""
    goal = np.asarray(tr.task["goal_poses"][piece][:3], dtype=float)
    acts = tr.tau - tr.dt
    acts = acts[(acts >= photo - 1e-9) & (acts <= min(t_last, photo + LOOK_S) + 1e-9)]
    seen_t = acts - reaction
    if len(tr.ee_t) and len(acts):
        cam = np.stack([np.interp(seen_t, tr.ee_t, tr.ee[:, c]) for c in range(3)], axis=1)
        off = (seen_t > photo) & (seen_t >= tr.ee_t[0]) & (np.linalg.norm(cam - goal, axis=1) > AT_PIECE_M)
        if off.any():
            return float(acts[int(np.argmax(off))])
    return photo + LOOK_S


def person_at(
    tr: Trial, person: Participant, rng: np.random.Generator, start_ns: int, dt_ns: int, t0: float
) -> tuple[Resume, int]:
    """The person after their act at the tick before the trial's last sample (``t0``: when their
    hand started, s on the run's clock), and the index of the piece blocked for them there (-1:
    none)."""
    start_s = start_ns / 1e9
    m = max(int(math.ceil(person.reach_s / tr.dt - 1e-9)), 1)
    tr = classify(tr, m)
    last = len(tr.tau) - 1
    t_last = float(tr.tau[last] - tr.dt)  # the act the last sample shows (s from the start)
    done_works = sorted((d, g) for g, _, d in tr.works if math.isfinite(d))
    done = [g for _, g in done_works]
    phase = int(tr.phase[last])
    path, _ = model_path(tr, m, person.reach_s, person.curvature)
    pos = path[last]
    # between choices by default: nothing under way, the hand where the path has it
    current, from_pos, t_reach, t_work, t_home = None, pos, _abs_act(tr, last, dt_ns), None, None
    rechosen, watching = False, None
    blocked = -1
    pieces = list(tr.task["objects"])
    working = [(g, s) for g, s, d in tr.works if not math.isfinite(d)]
    if phase == WORKING and working:
        g, s = working[-1]
        current, t_work = g, (int(round(s * 1e9)) + start_ns - dt_ns) / 1e9  # the act that started it
    elif phase == REACHING and tr.reaches:
        r = tr.reaches[-1]
        pos0 = path[r.i0 - 1] if r.i0 > 0 else np.array(HAND_REST)
        current, from_pos, i_leg, rechosen, run_path = _reach_under_way(tr, r, pos0, person, set(done))
        pos = run_path[-1]
        t_reach = _abs_act(tr, i_leg, dt_ns)
        watching = True if rechosen else bool(rng.random() < person.watchfulness)
    elif phase == WAITING:
        r = tr.reaches[-1] if tr.reaches else None
        if r is not None and r.goal is not None and r.goal not in done and r.goal not in dict(working):
            # blocked at the piece the reach ended at: the camera holds it
            current, from_pos, t_reach, rechosen = r.goal, pos, _abs_act(tr, r.i0, dt_ns), True
            blocked = pieces.index(r.goal)
        watching = bool(rng.random() < person.watchfulness)
    elif phase == FINISHED:
        fin = np.flatnonzero(tr.phase == FINISHED)
        t_home = _abs_act(tr, int(fin[0]), dt_ns)
        from_pos = path[int(fin[0]) - 1]
    photo_at, known_at, heard = _photos(tr, person, rng, start_s, t_last)
    seen = tuple(
        (float(t) / 1e9, (float(x[0]), float(x[1]), float(x[2])))
        for t, x in _camera_ticks(tr, start_ns, t_last)
    )
    resume = Resume(
        tuple(done),
        (float(pos[0]), float(pos[1]), float(pos[2])),
        current,
        (float(from_pos[0]), float(from_pos[1]), float(from_pos[2])),
        float(t_reach),
        t_work,
        t0,
        t_home,
        watching,
        rechosen,
        photo_at,
        known_at,
        heard,
        seen,
    )
    return resume, blocked


def _camera_ticks(tr: Trial, start_ns: int, t_last: float) -> list[tuple[int, np.ndarray]]:
    """The recorded camera (ns, m) at the ticks the person saw it, the last ``SEEN_S`` up to ``t_last``."""
    keep = (tr.ee_t <= t_last + 1e-9) & (tr.ee_t >= t_last - SEEN_S + 1e-9)
    return [(start_ns + int(round(t * 1e9)), x) for t, x in zip(tr.ee_t[keep], tr.ee[keep], strict=True)]


# -- the station ------------------------------------------------------------------------------------


def _before(log: Log, t_ns: int) -> list[Event]:
    return [e for e in log.events if e.t_ns <= t_ns]


def station_at(
    log: Log, t_ns: int, dt_ns: int, world: AssemblyWorld, hand: tuple[float, float, float], blocked: int
) -> WorldState:
    """The world's state at ``t_ns`` from the log (see the module docstring)."""
    pieces = world.pieces
    events = _before(log, t_ns)
    robot_done = tuple(any(_done(e, g, "robot") for e in events) for g in pieces)
    human_done = tuple(any(_done(e, g, "human") for e in events) for g in pieces)
    started = [
        str(e.data["object"]) for e in events if e.kind == "work_start" and e.data.get("by") == "human"
    ]
    human_on = next((pieces.index(g) for g in reversed(started) if not human_done[pieces.index(g)]), -1)
    q = _joints(log, t_ns, dt_ns)
    ee, jac = kinematics(q)
    near = _over(world, ee, robot_done)
    robot_blocked = near if near >= 0 and near == human_on else -1
    robot_on = near if near >= 0 and robot_blocked < 0 else -1
    hover = 0.0
    activity = _at(log, "robot/activity", t_ns)
    if robot_on >= 0:
        act = log.streams["robot/activity"]
        rows = act.values[act.t_ns <= t_ns, 0]
        run = int(np.argmax(rows[::-1] != 2)) if np.any(rows != 2) else len(rows)
        for _ in range(run):  # the world adds a tick at a time
            hover += dt_ns / 1e9
    return WorldState(
        t_ns,
        hand,
        q,
        ee,
        jac,
        robot_done,
        human_done,
        hover,
        int(_at(log, "human/phase", t_ns, BEFORE_START)),
        int(activity),
        tuple(events),
        any(e.kind == "trial_end" for e in events),
        human_on,
        robot_on,
        blocked,
        robot_blocked,
    )


def _done(e: Event, piece: str, by: str) -> bool:
    return e.kind == "done" and e.data.get("by") == by and e.data.get("object") == piece


def _at(log: Log, name: str, t_ns: int, default: float = 0.0) -> float:
    s = log.streams.get(name)
    if s is None or not len(s):
        return default
    i = int(np.searchsorted(s.t_ns, t_ns, side="right")) - 1
    return float(s.values[i, 0]) if i >= 0 else default


def _over(world: AssemblyWorld, ee: np.ndarray, robot_done: tuple[bool, ...]) -> int:
    """The piece the camera hovers over for its photo (``AssemblyWorld.step``'s rule), -1 none."""
    d = [math.dist(g, ee[:3]) for g in world._goal_xyz]
    i = int(np.argmin(d))
    if d[i] < HOVER_M and not robot_done[i] and quat_angle(ee[3:], world.goals[i, 3:]) < HOVER_RAD:
        return i
    return -1


# -- the hand-over --------------------------------------------------------------------------------


def hand_over(log: Log, t_ns: int, partner: Mapping[str, float] | None, seed: int) -> HandOver:
    """The station and the person of ``log`` at tick ``t_ns`` (``Scenario.hand_over``)."""
    meta = dict(log.metadata)
    _, drawn, task = closed_loop_setup(meta, seed)
    person = person_from(dict(partner), drawn.person) if partner is not None else drawn.person
    world = AssemblyWorld(task, person.noise_m)
    start = int(log.start_ns or t_ns)
    dt_ns = _tick(log)
    name = str(meta.get("log_id") or "the log")
    if t_ns <= start:  # the trial's start: the world's and the person's own
        q = np.array(_home_q())
        ee, jac = kinematics(q)
        n = len(world.pieces)
        ev = tuple(e for e in log.events if e.t_ns <= t_ns) or (Event(t_ns, "trial_start", {}),)
        state = WorldState(t_ns, HAND_REST, q, ee, jac, (False,) * n, (False,) * n, events=ev)
        return HandOver(world, AssemblyHuman(person, task), task, state)
    tr = read_trial(name, log, (t_ns - start) / 1e9)
    if int(tr.t_ns[-1]) != t_ns:
        raise FitError(name, f"no human/phase sample at the hand-over tick {t_ns} ns (the log's ticks)")
    rng = np.random.default_rng([seed, 0xA55E, 0x4A0D])  # what the recording cannot say
    t0 = start / 1e9 + START_S  # the person's first act is at the log's first tick
    resume, blocked = person_at(tr, person, rng, start, dt_ns, t0)
    state = station_at(log, t_ns, dt_ns, world, resume.pos, blocked)
    human = AssemblyHuman(person, task, resume=resume)
    return HandOver(world, human, task, state)


def _tick(log: Log) -> int:
    """The log's tick (ns): its ``human/phase`` spacing (the station's 10 Hz)."""
    s = log.streams.get("human/phase")
    if s is None or len(s) < 2:
        name = str(log.metadata.get("log_id") or "the log")
        raise FitError(name, "no human/phase stream (the hand-over needs what the person did per tick)")
    return int(np.median(np.diff(s.t_ns)))


__all__ = ["hand_over", "person_at", "station_at"]
