"""Assembly with precedence constraints (issue #7): a person and a Kinova JACO2 share a station.

Four workpieces stand in a row on the table (world frame as in ``reaching``: x along the
table, y toward the robot, z up, m). The person fastens, measures and unfastens them (the
study's Table 1); the robot hovers its camera over each one for a photo. Precedence:

========  =================================  ==========================================
 piece     human task                          constraint
========  =================================  ==========================================
 WP1       fasten 4 screws                     robot: the robot photographs after the human
 WP2       measure width and thickness         free
 WP3       unfasten 4 screws                   human: the human works after the photo
 WP4       fasten 4 screws                     robot
========  =================================  ==========================================

Constraint codes (the log's ``task/constraints`` stream and the pipelines): 1 robot, 2 human,
3 free. ``task/min_times`` holds each piece's minimum human task time (s).

The participant (``replay.studies.assembly.human``, re-exported here) makes minimum-jerk reaches
between pieces, works on each for its duration (at least the minimum time) and picks its order
with variability across synthetic participants; it watches the robot: it infers the robot's goal
piece from its motion seen a reaction delay late, skips or waits for a piece the robot heads for,
and knows a photo from the station's sound (or, without it, when the camera leaves the piece). It
never starts WP3 before it knows of the robot's photo; with every piece done it withdraws the hand
to its rest position. The hand is observed with the participant's tracking noise (about 2 cm per
axis, Kinect-class). The robot is the Kinova's kinematic model (pinocchio) at the station's back
right corner: its joints follow the commanded end-effector twist by damped least squares, and the
end-effector pose is forward kinematics. A photo is taken when the camera has hovered ``PHOTO_S``
within ``HOVER_M`` and ``HOVER_RAD`` of a piece's goal pose while the human does not work on that
piece (one agent per piece); the human model waits at a piece the camera holds. The trial ends
when every task of both is done.

World streams per tick: ``hand/pose``, ``robot/ee_pose`` (world frame), ``objects/<id>/pose``,
``task/constraints``, ``task/min_times``, ``task/goal_poses`` (the robot's goal pose per piece,
flattened G×7), ``task/robot_done`` and ``task/human_done`` (0/1 per piece), ``task/occupancy``
(per piece: 0 free, 1 under the robot's camera for its photo, 2 the human's), ``human/phase``
(0 reaching, 1 working, 2 waiting, 3 finished, 4 before the hand's start) and ``robot/activity``
(0 idle, 1 moving, 2 photographing). Events: ``trial_start``, ``work_start`` and ``done``
(``object``, ``by``), ``same_piece`` (``object``, ``blocked``: ``human`` or ``robot``, the agent
that had to wait), ``trial_end``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from replay import scenarios as registry
from replay.log import EPOCH_NS, POSE_COLUMNS, POSE_UNITS, TWIST_COLUMNS, TWIST_UNITS, Event, Log, Stream
from replay.pipelines.assembly import HOVER_M, HOVER_RAD, PHOTO_S  # one photo rule for world and robot
from replay.pipelines.base import Command, Context, Observation

from .human import (
    BEFORE_START,
    FREE,
    HAND_OFFSET,
    HAND_REST,
    HUMAN,
    PARTNER_KNOBS,
    ROBOT,
    AssemblyHuman,
    HandAction,
    Participant,
    check_partner,
    participant,
)

WORKPIECES = ("WP1", "WP2", "WP3", "WP4")
#: the study's Table 1: human task and constraint per workpiece
TABLE1 = {
    "WP1": ("fasten 4 screws", ROBOT),
    "WP2": ("measure width and thickness", FREE),
    "WP3": ("unfasten 4 screws", HUMAN),
    "WP4": ("fasten 4 screws", ROBOT),
}
#: minimum human task times (s): ours, from the tasks' sizes (4 screws take longer than 2 measures)
MIN_TIMES = {"WP1": 8.0, "WP2": 5.0, "WP3": 6.0, "WP4": 8.0}
#: m: the row of pieces, 12 cm apart (ours: the positions are configurable; the row is this tight
#: so that the JACO2 at the station's corner reaches every goal pose, which its pinocchio model with
#: the camera pointing down does to about 0.5 m from the base)
DEFAULT_POSITIONS = {
    "WP1": (-0.18, 0.0, 0.02),
    "WP2": (-0.06, 0.0, 0.02),
    "WP3": (0.06, 0.0, 0.02),
    "WP4": (0.18, 0.0, 0.02),
}
CAMERA_HEIGHT = 0.15  # m above a piece: the robot's goal pose
CAMERA_QUAT = (1.0, 0.0, 0.0, 0.0)  # camera (the end effector's z axis) pointing down
#: m, world frame; the base's axes are the world's. The JACO2 stands at the station's back right
#: corner (issue #18: the study's arm is at the corner, not the centre): beside WP4's end of the row,
#: 25 cm behind it, on the far side from the person
ROBOT_BASE = (0.20, 0.25, 0.0)
CONTROL_HZ = 10.0  # the planner's rate: a hindsight decision and a twist every 0.1 s
MAX_S = 120.0
MOVING_SPEED = 0.005  # m/s (or rad/s): a slower commanded twist leaves the robot idle
DLS_DAMPING = 1e-3
COLUMNS = {
    "hand/pose": (POSE_COLUMNS, POSE_UNITS, "world"),
    "robot/ee_pose": (POSE_COLUMNS, POSE_UNITS, "world"),
    "human/phase": (("phase",), ("index",)),
    "robot/activity": (("activity",), ("index",)),
}


def goal_pose(position: tuple[float, float, float]) -> tuple[float, ...]:
    """The camera pose over a piece: ``CAMERA_HEIGHT`` above it, pointing down (x y z qx qy qz qw)."""
    return (position[0], position[1], position[2] + CAMERA_HEIGHT, *CAMERA_QUAT)


def description(positions: dict | None = None) -> dict[str, Any]:
    """The task as pipelines get it (``Context.scenario``): objects (m), goal poses, constraints
    (1 robot, 2 human, 3 free), minimum times (s), the robot's home (m)."""
    pos = {k: tuple(float(x) for x in v) for k, v in sorted((positions or DEFAULT_POSITIONS).items())}
    return {
        "objects": {k: list(v) for k, v in pos.items()},
        "goal_poses": {k: list(goal_pose(v)) for k, v in pos.items()},
        "constraints": {k: TABLE1.get(k, ("", FREE))[1] for k in pos},
        "min_times": {k: MIN_TIMES.get(k, 5.0) for k in pos},
        "tasks": {k: TABLE1.get(k, ("work", FREE))[0] for k in pos},
        "robot_home": list(robot_home()[:3]),
    }


# -- the robot: Kinova kinematics driven by a twist ------------------------------------------


@functools.cache
def _kinova():
    from replay.kinematics import load_robot

    return load_robot("kinova")


@functools.cache
def _home_q() -> tuple[float, ...]:
    return tuple(_kinova().q_neutral)


def robot_home() -> np.ndarray:
    return ee_pose(np.array(_home_q()))


@functools.cache
def _to_world() -> np.ndarray:
    """6×6 map from pinocchio's world axes to the base's (= the station's) for a twist or Jacobian."""
    rot = _kinova()._base_inv.rotation
    out = np.zeros((6, 6))
    out[:3, :3] = out[3:, 3:] = rot
    return out


def kinematics(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(end-effector pose x y z qx qy qz qw in the world frame, its 6×n Jacobian in world axes) at
    ``q``, from one pass of pinocchio; the quaternion is taken with qw >= 0 as ``RobotModel.fk``."""
    r = _kinova()
    cfg = r._config(q)
    pin.computeJointJacobians(r.model, r._data, cfg)
    m = r._base_inv * pin.updateFramePlacement(r.model, r._data, r._ee_id)
    quat = pin.Quaternion(m.rotation).coeffs()
    quat = quat / np.linalg.norm(quat) * (1.0 if quat[3] >= 0 else -1.0)
    pose = np.concatenate([m.translation + ROBOT_BASE, quat])
    jac = pin.getFrameJacobian(r.model, r._data, r._ee_id, pin.LOCAL_WORLD_ALIGNED)
    return pose, _to_world() @ jac


def ee_pose(q: np.ndarray) -> np.ndarray:
    """End-effector pose (x y z qx qy qz qw) in the world frame."""
    return kinematics(q)[0]


_EYE6 = np.eye(6)


def follow_twist(q: np.ndarray, twist: np.ndarray, dt_s: float, jac: np.ndarray | None = None) -> np.ndarray:
    """Joint angles after ``dt_s`` of following ``twist`` (damped least squares, limits clamped);
    ``jac`` is the Jacobian at ``q`` when the caller has it."""
    if not np.any(twist):
        return q
    if jac is None:
        jac = kinematics(q)[1]
    dq = jac.T @ np.linalg.solve(jac @ jac.T + DLS_DAMPING * _EYE6, twist)
    return _kinova()._clamp(q + dq * dt_s)


def quat_angle(a: np.ndarray, b: np.ndarray) -> float:
    """Angle (rad) of the rotation between two unit quaternions (scalar last)."""
    dot = abs(float(np.dot(a, b)))
    return 2.0 * float(np.arccos(min(1.0, dot)))


# -- the synthetic participant: ``human.py`` (re-exported here) ----------------------------------


# -- the world --------------------------------------------------------------------------------


@dataclass(frozen=True)
class WorldState:
    """A copyable value: time, hand (m), joint angles (rad), done flags, hover time, events."""

    t_ns: int
    hand: tuple[float, ...]
    q: np.ndarray  # (never written to, like every array here)
    ee: np.ndarray  # the end-effector pose at q (world frame) and its Jacobian, kept to spare
    jac: np.ndarray  # a second pass of the kinematics
    robot_done: tuple[bool, ...]
    human_done: tuple[bool, ...]
    hover_s: float = 0.0
    phase: int = BEFORE_START
    activity: int = 0
    events: tuple[Event, ...] = ()
    ended: bool = False
    human_on: int = -1  # the piece the human works on (-1: none)
    robot_on: int = -1  # the piece the camera hovers over for its photo (-1: none)
    human_blocked: int = -1  # the piece the human waits at because the robot holds it
    robot_blocked: int = -1  # the piece the camera waits over because the human works on it


class AssemblyWorld:
    """The station: pieces, the hand the human model moves, the Kinova driven by the twist.

    One agent per piece (the study: human and robot cannot work on one piece at the same time):
    the camera's hover over a piece the human works on does not count toward its photo, and the
    human model waits at a piece the camera holds (``task/occupancy``: 0 free, 1 the robot's, 2
    the human's); each such wait is a ``same_piece`` event (``object``, ``blocked``: who waits).
    ``noise_m`` is the hand tracking's standard deviation per axis (m)."""

    def __init__(self, task: dict, noise_m: float = 0.02) -> None:
        self.task = task
        self.pieces = tuple(task["objects"])
        self.positions = {g: np.array(task["objects"][g], dtype=float) for g in self.pieces}
        self.goals = np.array([task["goal_poses"][g] for g in self.pieces], dtype=float)
        self._goal_xyz = [tuple(float(x) for x in g[:3]) for g in self.goals]
        self.noise_m = noise_m
        self.columns = dict(COLUMNS)
        self._static = {
            "task/constraints": np.array([float(task["constraints"][g]) for g in self.pieces]),
            "task/min_times": np.array([float(task["min_times"][g]) for g in self.pieces]),
            "task/goal_poses": self.goals.reshape(-1).copy(),
            **{f"objects/{g}/pose": np.array([*self.positions[g], 0.0, 0.0, 0.0, 1.0]) for g in self.pieces},
        }
        for g in self.pieces:
            self.columns[f"objects/{g}/pose"] = (POSE_COLUMNS, POSE_UNITS, "world")
        self.columns["task/constraints"] = (self.pieces, ("code",) * len(self.pieces))
        self.columns["task/min_times"] = (self.pieces, ("s",) * len(self.pieces))
        self.columns["task/robot_done"] = (self.pieces, ("1",) * len(self.pieces))
        self.columns["task/human_done"] = (self.pieces, ("1",) * len(self.pieces))
        self.columns["task/occupancy"] = (self.pieces, ("code",) * len(self.pieces))
        self.columns["task/goal_poses"] = (
            tuple(f"{g}.{c}" for g in self.pieces for c in POSE_COLUMNS),
            POSE_UNITS * len(self.pieces),
            "world",
        )

    def reset(self, ctx: Context) -> WorldState:
        self.rng = ctx.rng
        n = len(self.pieces)
        ev = (Event(EPOCH_NS, "trial_start", {}),)
        q = np.array(_home_q())
        ee, jac = kinematics(q)
        return WorldState(EPOCH_NS, HAND_REST, q, ee, jac, (False,) * n, (False,) * n, events=ev)

    def observe(self, state: WorldState) -> Observation:
        hand = np.array([*state.hand, 0.0, 0.0, 0.0, 1.0])
        if self.noise_m:
            hand[:3] += self.rng.normal(0, self.noise_m, 3)
        values = {
            "hand/pose": hand,
            "robot/ee_pose": state.ee,
            "task/robot_done": np.array(state.robot_done, dtype=float),
            "task/human_done": np.array(state.human_done, dtype=float),
            "task/occupancy": self._occupancy(state),
            "human/phase": np.array([float(state.phase)]),
            "robot/activity": np.array([float(state.activity)]),
            **self._static,  # constant arrays, never written to
        }
        return Observation(state.t_ns, values, {k: state.t_ns for k in values})

    def _occupancy(self, state: WorldState) -> np.ndarray:
        occ = np.zeros(len(self.pieces))
        if state.robot_on >= 0:
            occ[state.robot_on] = 1.0
        if state.human_on >= 0:
            occ[state.human_on] = 2.0
        return occ

    def step(self, state: WorldState, command: Command, human: HandAction, dt_ns: int) -> WorldState:
        t = state.t_ns + dt_ns
        dt_s = dt_ns / 1e9
        twist = np.asarray(command.twist, dtype=float)
        vx, vy, vz, wx, wy, wz = (float(x) for x in twist)
        moving = math.sqrt(vx * vx + vy * vy + vz * vz) > MOVING_SPEED or (
            math.sqrt(wx * wx + wy * wy + wz * wz) > MOVING_SPEED
        )
        if vx or vy or vz or wx or wy or wz:
            q = follow_twist(state.q, twist, dt_s, state.jac)
            ee, jac = kinematics(q)
        else:  # an idle robot stays where it is: no kinematics to compute
            q, ee, jac = state.q, state.ee, state.jac
        events = state.events
        robot_done, human_done = state.robot_done, state.human_done
        human_on = state.human_on
        if human.started:
            k = self.pieces.index(human.started)
            if state.robot_on == k:
                raise RuntimeError(f"the human model started {human.started} while the robot holds it")
            human_on = k
            events += (Event(t, "work_start", {"object": human.started, "by": "human"}),)
        if human.finished:
            i = self.pieces.index(human.finished)
            human_done = human_done[:i] + (True,) + human_done[i + 1 :]
            human_on = -1 if human_on == i else human_on
            events += (Event(t, "done", {"object": human.finished, "by": "human"}),)
        human_blocked = self.pieces.index(human.blocked) if human.blocked else -1
        if human_blocked >= 0 and human_blocked != state.human_blocked:
            events += (Event(t, "same_piece", {"object": human.blocked, "blocked": "human"}),)
        # the camera over a piece not yet photographed: hovering there counts toward its photo,
        # unless the human works on that piece (one agent per piece)
        ex, ey, ez = float(ee[0]), float(ee[1]), float(ee[2])
        i, best = -1, HOVER_M
        for k, (gx, gy, gz) in enumerate(self._goal_xyz):
            d = math.sqrt((gx - ex) ** 2 + (gy - ey) ** 2 + (gz - ez) ** 2)
            if d < best:
                i, best = k, d
        over = i >= 0 and not robot_done[i] and quat_angle(ee[3:], self.goals[i, 3:]) < HOVER_RAD
        robot_blocked = i if over and i == human_on else -1
        if robot_blocked >= 0 and robot_blocked != state.robot_blocked:
            events += (Event(t, "same_piece", {"object": self.pieces[i], "blocked": "robot"}),)
        over = over and robot_blocked < 0
        hover = state.hover_s + dt_s if over else 0.0
        robot_on = i if over else -1
        if over and hover >= PHOTO_S - 1e-9:
            robot_done, hover, robot_on = robot_done[:i] + (True,) + robot_done[i + 1 :], 0.0, -1
            events += (Event(t, "done", {"object": self.pieces[i], "by": "robot"}),)
        activity = 2 if over else 1 if moving else 0
        ended = all(robot_done) and all(human_done)
        if ended and not state.ended:
            events += (Event(t, "trial_end", {}),)
        p = human.position
        return WorldState(
            t,
            (float(p[0]), float(p[1]), float(p[2])),
            q,
            ee,
            jac,
            robot_done,
            human_done,
            hover,
            int(human.phase),
            activity,
            events,
            ended,
            human_on,
            robot_on,
            human_blocked,
            robot_blocked,
        )

    def done(self, state: WorldState) -> bool:
        return state.ended

    def events(self, state: WorldState) -> tuple[Event, ...]:
        return state.events


# -- set-up, synthesis ------------------------------------------------------------------------


def _task(metadata: dict) -> dict:
    desc = dict(metadata.get("scenario_description") or {})
    base = description({k: tuple(v) for k, v in desc["objects"].items()} if desc.get("objects") else None)
    base.update({k: v for k, v in desc.items() if k in base})
    return base


def closed_loop_setup(metadata: dict, seed: int = 0) -> tuple[AssemblyWorld, AssemblyHuman, dict]:
    """The world, participant (``metadata["participant"]``, drawn with the log's synthesis seed,
    else ``seed``, with the log's partner overrides ``metadata["partner"]``) and task description
    that re-simulate an assembly log's trial."""
    task = _task(metadata)
    person = participant(
        int(metadata.get("participant", 1)),
        int(metadata.get("seed", seed)),
        tuple(task["objects"]),
        metadata.get("partner") or {},
    )
    return AssemblyWorld(task, person.noise_m), AssemblyHuman(person, task), task


def plan_log(meta: dict) -> Log:
    """The trial's plan only: the station's static streams (one sample each) and the metadata that
    ``closed_loop_setup`` re-simulates from; what a closed-loop comparison needs, small to store."""
    world, _, task = closed_loop_setup(meta, int(meta.get("seed", 0)))
    streams = [
        Stream(
            k,
            np.array([EPOCH_NS]),
            v[None, :],
            *world.columns.get(k, (tuple(f"v{i}" for i in range(len(v))),)),
        )
        for k, v in sorted(world._static.items())
    ]
    return Log.from_streams(streams, [Event(EPOCH_NS, "trial_start", {})], metadata=meta)


def synthesize(
    participant: int = 1,
    trial: int = 1,
    seed: int = 0,
    condition: str = "",
    partner: dict[str, float] | None = None,
) -> Log:
    """One trial as a log, the robot run by ``condition`` (a pipeline name; default
    ``assembly-hindsight``): every world stream at ``CONTROL_HZ`` plus ``robot/cmd_twist``.
    ``condition="plan"`` gives the trial's plan only (``plan_log``), for closed-loop comparisons.
    ``partner`` overrides the participant's drawn values (``PARTNER_KNOBS``: multipliers, 1.0 the
    drawn value); a non-empty one is kept in ``metadata["partner"]``."""
    partner = check_partner(partner)
    from replay.engine import run_closed_loop
    from replay.pipelines import make_pipeline

    pipe = condition.strip() or "assembly-hindsight"
    meta = {
        "log_id": f"assembly-p{participant:02d}-t{trial:02d}",
        "scenario": "assembly",
        "participant": participant,
        "trial": trial,
        "condition": condition,
        "seed": seed,
        "pipeline": pipe,
        "scenario_description": description(),
    }
    if partner:
        meta["partner"] = partner
    if pipe == "plan":
        return plan_log({**meta, "pipeline": ""})
    world, human, task = closed_loop_setup(meta, seed)
    run = run_closed_loop(
        world,
        human,
        make_pipeline(pipe),
        task,
        CONTROL_HZ,
        seed=seed * 1000 + trial,
        max_s=MAX_S,
        metadata=meta,
    )
    cmd = run.outputs["command/twist"]
    streams = [
        *run.world.streams.values(),
        Stream("robot/cmd_twist", cmd.t_ns, cmd.values, TWIST_COLUMNS, TWIST_UNITS, "world"),
    ]
    return Log.from_streams(streams, run.world.events, metadata=meta)


__all__ = [
    "AssemblyWorld",
    "AssemblyHuman",
    "HAND_OFFSET",
    "HandAction",
    "Participant",
    "PARTNER_KNOBS",
    "closed_loop_setup",
    "participant",
    "synthesize",
    "description",
]


def _from_recording(log: Log) -> Log | None:
    from .recorded import adopt  # a recorded station's arrays as this scenario's streams

    return adopt(log)


#: the scenario as the registry knows it (entry point ``hrc_replay.scenarios``, name "assembly")
SCENARIO = registry.Scenario(
    "assembly",
    "a person and a Kinova JACO2 at four workpieces with precedence constraints (issue #7)",
    synthesize,
    closed_loop_setup,
    rate_hz=CONTROL_HZ,
    max_s=MAX_S,
    from_recording=_from_recording,
    partner=dict(PARTNER_KNOBS),
    fit_partner="replay.studies.assembly.fit:fit",  # imported when first used
    hand_over="replay.studies.assembly.handover:hand_over",
    fidelity={"hand/pose": 3, "robot/ee_pose": 3},
    recorded_pipeline=lambda metadata: str(metadata.get("pipeline") or ""),  # synthesize records it
)
