"""A co-transport log continued in closed loop from a tick (``replay run LOG --closed-loop --from S``).

**The world at the tick** comes from the log: the grasp point's position and heading
(``robot/ee_pose``, m and rad, world frame) and its velocity (the derivative of a cubic spline
through the 100 Hz poses, half a millisecond before the tick: the semi-implicit step's velocity);
the latest ``human/wrench`` and ``robot/wrench`` samples; the person's muscle drive (the mean
recorded fx, fy of the last 5 ms: the planar tremor is not told apart from it, and fz's tremor is
fz's excess over the person's lift); the wrist sensor's offset (the mean of ``robot/wrench`` less
the person's wrench carried through the tray, ``F_h - m_tray a``, over the recording: a tare is
constant through a trial); the events before the tick, and whether the trial has ended.

**The person at the tick** is the simulated person run over the recording up to the tick: each
20 ms tick before it, the person observes the recorded pose and decides, so its phase (waiting,
moving, dwelling), its reach, its re-planning clock and its current plan are the ones the
recording implies, and ``CotransportHuman(..., resume=snapshot)`` keeps them through ``reset``.

- Without a partner file it is the scenario's own simulated participant and plan, drawn from the
  log's participant, trial and synthesis seed (``closed_loop_setup``): on a synthesised log it
  makes the recorded decisions exactly.
- With a partner (``replay fit-partner``), its parameters are the fitted ones (each one the fit
  does not give, or gives as NaN, from the log's simulated participant) and its plan is the
  recording's: the spots and the order of the ``target`` events, which reaches began toward a
  decoy (``change_of_mind``), the goal headings from the recorded heading at ``reached``, each
  reach's reaction delay from the fit's reach starts on this log, and each switch timed so that
  it falls on its recorded tick.

What it cannot rebuild: the person's choices after the tick are the recorded ones (which spot
follows, whether a reach starts toward a decoy, when it switches): whether the person would have
chosen otherwise with another robot is not in the recording (nor in the model, whose choices do
not depend on the robot). The tremor's planar state and the sensor noise are not recorded: they
continue from the run's generator (``seed`` is not used; nothing else is drawn).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import fields, replace

import numpy as np
from scipy.interpolate import CubicSpline

from replay.handover import HandOver
from replay.log import Event, Log
from replay.partner_fit import FitError
from replay.pipelines.base import Context, Observation

from .fit import DT_NS, fit_trials
from .human import CotransportHuman, HumanParams, Reach, TrialPlan, participant_params, plan_trial
from .world import GRIP_M, I_TRAY, MAX_S, PHYSICS_DT_NS, TRAY_KG, Z_HOLD_M, CotransportWorld, WorldState

DRIVE_MS = 5  # ms of recorded force averaged for the muscle drive at the tick


def _source(log: Log) -> str:
    return str(log.metadata.get("log_id", "") or "the log")


def _need(log: Log, name: str, why: str):
    s = log.streams.get(name)
    if s is None or not len(s):
        raise FitError(_source(log), f"no {name} stream ({why})")
    return s


def _yaw(q: np.ndarray) -> np.ndarray:
    """Headings (rad) of ``POSE_COLUMNS`` rows (a rotation about z)."""
    return 2.0 * np.arctan2(q[..., 5], q[..., 6])


def _pose_spline(log: Log) -> tuple[CubicSpline, int]:
    """A spline of the grasp point's x, y, z and heading over the log's time (s from its start)."""
    pose = _need(log, "robot/ee_pose", "the hand-over needs the tray's pose")
    t0 = int(pose.t_ns[0])
    vals = np.column_stack([pose.values[:, :3], np.unwrap(_yaw(pose.values))])
    if len(pose) < 2:
        vals = np.vstack([vals, vals])
        return CubicSpline([0.0, 1.0], vals, axis=0), t0
    return CubicSpline((pose.t_ns - t0) * 1e-9, vals, axis=0), t0


def _at(stream, t_ns: int) -> np.ndarray:
    """The stream's last sample at or before ``t_ns`` (its first before any)."""
    i = int(np.searchsorted(stream.t_ns, t_ns, side="right")) - 1
    return np.asarray(stream.values[max(i, 0)], dtype=float)


def sensor_offset(log: Log) -> tuple[float, ...]:
    """The wrist sensor's offsets (N, N·m): ``robot/wrench`` less the person's wrench carried
    through the tray (``world``: F_s = F_h - m a, the inertial moments about the grasp point),
    averaged over the recording (the white noise averages out)."""
    hw = _need(log, "human/wrench", "the hand-over needs the person's force")
    ft = _need(log, "robot/wrench", "the hand-over needs the wrist sensor")
    spline, t0 = _pose_spline(log)
    n = min(len(hw), len(ft))
    t = hw.t_ns[:n]
    s = (t - t0) * 1e-9 - 0.5 * PHYSICS_DT_NS * 1e-9
    acc = spline(s, 2)  # ax ay az alpha over each sample's millisecond
    yaw = spline(s)[:, 3]
    c, si = np.cos(yaw), np.sin(yaw)
    ax, ay, az, alpha = acc.T
    h, f = np.asarray(hw.values[:n], dtype=float), np.asarray(ft.values[:n], dtype=float)
    hc = 0.5 * GRIP_M
    inertial = np.column_stack(
        [
            -TRAY_KG * ax,
            -TRAY_KG * ay,
            -TRAY_KG * az,
            -hc * si * TRAY_KG * az,
            hc * c * TRAY_KG * az,
            -hc * (c * TRAY_KG * ay - si * TRAY_KG * ax) - I_TRAY * alpha,
        ]
    )
    return tuple(float(v) for v in np.mean(f - (h + inertial), axis=0))


def _params(log: Log, partner: Mapping[str, float] | None) -> HumanParams:
    """The fitted parameters over the log's simulated participant (the population's draw)."""
    meta = log.metadata
    drawn = participant_params(int(meta.get("participant", 1) or 1), int(meta.get("seed", 0) or 0),
                               meta.get("partner") or {})  # fmt: skip
    if partner is None:
        return drawn
    names = {f.name for f in fields(HumanParams)} - {"style"}
    given = {k: float(v) for k, v in partner.items() if k in names and math.isfinite(float(v))}
    if "p_change" in given:
        given["p_change"] = min(max(given["p_change"], 0.0), 0.9)
    return replace(drawn, **given)


def recorded_plan(log: Log, params: HumanParams) -> TrialPlan:
    """The trial's plan as the recording shows it (see the module docstring), for a person with
    ``params``; the reach starts come from the partner fit's search on this log."""
    (tr,) = fit_trials([(_source(log), log)])
    pose = _need(log, "robot/ee_pose", "the hand-over needs the tray's pose")
    x0 = _at(pose, tr.t0)
    spots: dict[int, list[float]] = {}
    for e in log.events:
        if e.kind == "target" and "x" in e.data:
            spots.setdefault(
                int(e.data.get("index", len(spots))), [float(e.data["x"]), float(e.data["y"]), 0.0]
            )
    desc = list((log.metadata.get("scenario_description") or {}).get("targets") or [])
    count = max(len(desc), max(spots, default=-1) + 1)
    targets = [spots.get(i, [*(float(v) for v in desc[i][:2]), 0.0] if i < len(desc) else [0.0, 0.0, 0.0])
               for i in range(count)]  # fmt: skip
    reaches = []
    for g, r in zip(tr.go, tr.reaches, strict=True):
        if r.reached >= 0:  # the goal's heading: where the wrist brought the tray
            targets[r.goal_index][2] = float(_yaw(_at(pose, r.reached)))
        delay = (g - r.adopt - 0.5 * DT_NS) * 1e-9
        switch = 0.45
        if r.switch >= 0:  # timed to fall on the recorded tick (human.act: t_go + switch * duration)
            p = tr.tick_pos[(g - tr.t0) // DT_NS]
            dur = max(0.6, math.dist(p, r.decoy or r.goal) / params.speed_m_s)
            switch = (r.switch - g - 0.5 * DT_NS) * 1e-9 / dur
        reaches.append(Reach(r.goal_index, r.decoy_index, float(switch), float(delay)))
    seen = {r.goal_index for r in tr.reaches} | {r.decoy_index for r in tr.reaches}
    for i in range(count):  # spots the recording never reached: plain reaches, in order
        if i not in seen:
            reaches.append(Reach(i, -1, 0.45, params.delay_s))
    start = (float(x0[0]), float(x0[1]), float(_yaw(x0)))
    return TrialPlan(start, tuple(tuple(t) for t in targets), tuple(reaches))


def _replayed(human: CotransportHuman, log: Log, t_ns: int, ctx: Context) -> CotransportHuman:
    """The person run over the recorded poses of every tick before ``t_ns``."""
    pose = _need(log, "robot/ee_pose", "the hand-over needs the tray's pose")
    human.reset(ctx)
    start = int(pose.t_ns[0])
    idx = np.searchsorted(pose.t_ns, np.arange(start, t_ns, DT_NS), side="right") - 1
    for k, i in enumerate(idx.tolist()):
        t = start + k * DT_NS
        human.act(t, Observation(t, {"robot/ee_pose": pose.values[max(i, 0)]}, {"robot/ee_pose": t}))
    return human


def world_state(log: Log, t_ns: int, human: CotransportHuman, params: HumanParams) -> WorldState:
    """The world's state at tick ``t_ns`` from the log (see the module docstring)."""
    hw = _need(log, "human/wrench", "the hand-over needs the person's force")
    ft = _need(log, "robot/wrench", "the hand-over needs the wrist sensor")
    spline, t0 = _pose_spline(log)
    s = (t_ns - t0) * 1e-9
    if t_ns <= t0:  # the trial's start: at rest, nothing pushed yet
        vx = vy = vz = wz = 0.0
    else:
        vx, vy, vz, wz = (float(v) for v in spline(s - 0.5 * PHYSICS_DT_NS * 1e-9, 1))
    recent = hw.values[(hw.t_ns > t_ns - DRIVE_MS * PHYSICS_DT_NS) & (hw.t_ns <= t_ns)]
    if t_ns <= t0 or not len(recent):
        drive, nz = (0.0, 0.0), 0.0
    else:
        drive = (float(recent[:, 0].mean()), float(recent[:, 1].mean()))
        nz = float(recent[:, 2].mean()) - params.lift_n
    row = _at(log.streams["robot/ee_pose"], t_ns)  # the recorded sample at the tick, exactly
    x, y, z, yaw = float(row[0]), float(row[1]), float(row[2]), float(_yaw(row))
    index = max(int(human.index), 0)
    tx, ty, _ = human.plan.targets[index]
    before = tuple(e for e in log.events if e.t_ns < t_ns)
    ended = any(e.kind == "trial_end" and e.t_ns <= t_ns for e in log.events)
    return WorldState(
        t_ns, x, y, z, yaw, vx, vy, vz, wz, (0.0, 0.0, nz, 0.0), drive,
        tuple(float(v) for v in _at(hw, t_ns)), tuple(float(v) for v in _at(ft, t_ns)), index, tx, ty,
        before, ended,
    )  # fmt: skip


def _task(plan: TrialPlan) -> dict:
    return {
        "targets": [[x, y, Z_HOLD_M] for x, y, _ in plan.targets],
        "start": [plan.start[0], plan.start[1], Z_HOLD_M],
        "grip_m": GRIP_M,
        "max_s": MAX_S,
        "objects": {},
    }


def hand_over(log: Log, t_ns: int, partner: Mapping[str, float] | None, seed: int) -> HandOver:
    """The world's state and the person of ``log`` at tick ``t_ns`` (``Scenario.hand_over``)."""
    meta = log.metadata
    _need(log, "robot/ee_pose", "the hand-over needs the tray's pose")
    params = _params(log, partner)
    if partner is None:
        p, trial, s = int(meta.get("participant", 1)), int(meta.get("trial", 1)), int(meta.get("seed", 0))
        plan = plan_trial(params, p, trial, s)
    else:
        plan = recorded_plan(log, params)
    task = _task(plan)
    ctx = Context(task, dict(meta), np.random.default_rng(seed), DT_NS)  # the person draws nothing
    person = _replayed(CotransportHuman(params, plan), log, t_ns, ctx)
    state = world_state(log, t_ns, person, params)
    human = CotransportHuman(params, plan, resume=person.snapshot())
    world = CotransportWorld(plan, offset=sensor_offset(log), start_ns=int(log.start_ns or t_ns))
    return HandOver(world, human, task, state)


def replayed_events(log: Log, t_ns: int, partner: Mapping[str, float] | None = None) -> list[Event]:
    """The events the hand-over's person makes while run over the recording before ``t_ns`` (a
    check that it decides as the recorded person did)."""
    params = _params(log, partner)
    meta = log.metadata
    if partner is None:
        plan = plan_trial(
            params, int(meta.get("participant", 1)), int(meta.get("trial", 1)), int(meta.get("seed", 0))
        )
    else:
        plan = recorded_plan(log, params)
    pose = _need(log, "robot/ee_pose", "the hand-over needs the tray's pose")
    human = CotransportHuman(params, plan)
    human.reset(Context(_task(plan), dict(meta), np.random.default_rng(0), DT_NS))
    start = int(pose.t_ns[0])
    out: list[Event] = []
    for t in range(start, t_ns, DT_NS):
        row = _at(pose, t)
        out.extend(human.act(t, Observation(t, {"robot/ee_pose": row}, {"robot/ee_pose": t})).events)
    return out


class _Demonstrator:
    """The teleoperator at the settings a demonstration stored (``metadata["demonstrator"]``:
    its reaction time drawn per trial), read at reset: the controller that drove the recording."""

    def reset(self, ctx: Context) -> None:
        from .teleop import Teleoperator

        self.inner = Teleoperator(**dict(ctx.metadata.get("demonstrator") or {}))
        self.inner.reset(ctx)

    def command(self, t_ns: int, obs: Observation, intent):
        return self.inner.command(t_ns, obs, intent)


def demonstrator():
    """A pipeline of each log's own demonstrator (``-p replay.studies.cotransport.handover:demonstrator``):
    ``ct-teleop`` at the settings the log's metadata stores, for ``replay fidelity`` over many
    demonstrations (``ct-teleop`` takes one setting for all)."""
    from replay.pipelines.base import Pipeline
    from replay.pipelines.cotransport import HUMAN, STATE, NoBelief

    return Pipeline(
        "ct-demonstrator", NoBelief(), _Demonstrator(), (STATE, HUMAN, "robot/ee_pose", "truth/human_target")
    )


__all__ = ["demonstrator", "hand_over", "recorded_plan", "replayed_events", "sensor_offset", "world_state"]
