"""The pick-and-place study (issue #6): a person and a Franka Panda each pick objects from a
50 cm table and place them in a shared container; the robot's target comes from four coupled
neural fields (``dnf-anticipatory`` / ``dnf-non-anticipatory``).

World frame (m): origin at the table centre, the three objects in a row along y at x = 0
(y = −0.125, 0, 0.125: field positions 12.5, 25 and 37.5 cm), z up. The person sits at x < 0,
the Panda's base stands at x = 0.65 facing the table (turned π about z), the container at
y = 0.35 at the table's end, reachable by both.

The robot's end effector moves by the commanded twist (capped at ``MAX_EE_SPEED``, below the
Panda's 1.7 m/s Cartesian limit); its joints follow by damped least-squares IK (pinocchio,
warm-started from the previous tick), so logs carry ``robot/joints``. An agent grasps an object by
coming within ``GRASP_RADIUS`` of it while going for it; it holds still for its grasp time,
carries, and places (one agent at the container at a time; the other waits, which is idle time).

Streams: ``hand/pose``, ``robot/ee_pose``, ``robot/joints``, ``robot/gripper`` (1 holding),
``objects/<id>/pose``, ``objects/taken`` (one column per object: 1 once an agent grasped it),
``container/busy``, and the truth: ``truth/human_target`` and
``truth/robot_target`` (object index, −1 none), ``truth/human_phase`` and ``truth/robot_phase``
(index into ``PHASES``). Events: ``trial_start``, ``target`` (the person's choice),
``change_of_mind``, ``grasp`` and ``place`` (with ``by`` and ``object``), ``trial_end``.

``synthesize`` runs one trial in closed loop with the study's robot (the condition names the
pipeline, ``anticipatory`` by default) and returns the world's log; ``closed_loop_setup``
re-simulates a log's participant and trial against another pipeline.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from replay import scenarios as registry
from replay.log import EPOCH_NS, POSE_COLUMNS, POSE_UNITS, Event, Log
from replay.pipelines.base import Command, Context, Observation

from .human import PARTNER_KNOBS, PHASES, HandAction, PickAndPlaceHuman, check_partner

OBJECTS = {"A": (0.0, -0.125, 0.05), "B": (0.0, 0.0, 0.05), "C": (0.0, 0.125, 0.05)}
CONTAINER = (0.0, 0.35, 0.08)
HAND_REST = (-0.35, -0.05, 0.10)
ROBOT_HOME = (0.35, 0.0, 0.25)
ROBOT_BASE = (0.65, 0.0, 0.0)
GRASP_RADIUS = 0.02  # m
PLACE_RADIUS = 0.03  # m
MAX_EE_SPEED = 1.0  # m/s
ROBOT_GRASP_S, ROBOT_PLACE_S = 0.5, 0.4
RATE_HZ = 50.0
MAX_S = 40.0
CONDITIONS = {"anticipatory": "dnf-anticipatory", "non-anticipatory": "dnf-non-anticipatory"}


def task_description() -> dict:
    return {
        "objects": {k: list(v) for k, v in OBJECTS.items()},
        "container": list(CONTAINER),
        "robot_home": list(ROBOT_HOME),
        "robot_base": list(ROBOT_BASE),
        "hand_rest": list(HAND_REST),
        "table_length_m": 0.5,
    }


def _to_base(p: np.ndarray) -> np.ndarray:
    """World → Panda base frame (the base is turned π about z)."""
    d = np.asarray(p, dtype=float) - np.array(ROBOT_BASE)
    return np.array([-d[0], -d[1], d[2]])


@dataclass(frozen=True)
class WorldState:
    """A value: time, hand, end effector, joints, where each object is and who holds it, and the
    agents' phases (``events`` accumulate)."""

    t_ns: int
    hand: np.ndarray
    ee: np.ndarray
    q: np.ndarray
    objects: dict  # id -> position
    holder: dict  # id -> "", "human", "robot", "container"
    robot_phase: str = "wait"
    robot_until: int = 0
    robot_target: str = ""
    human_phase: str = "wait"
    human_target: str = ""
    placing: str = ""  # who is at the container
    events: tuple = ()


class PickAndPlaceWorld:
    columns = {
        "hand/pose": (POSE_COLUMNS, POSE_UNITS, "world"),
        "robot/ee_pose": (POSE_COLUMNS, POSE_UNITS, "world"),
        **{f"objects/{k}/pose": (POSE_COLUMNS, POSE_UNITS, "world") for k in OBJECTS},
        "robot/gripper": (("closed",), ("1",)),
        "container/busy": (("busy",), ("1",)),
        "objects/taken": (tuple(sorted(OBJECTS)), ("1",) * len(OBJECTS)),
        "truth/human_target": (("index",),),
        "truth/robot_target": (("index",),),
        "truth/human_phase": (("index",),),
        "truth/robot_phase": (("index",),),
    }

    def __init__(self, ik: bool = True) -> None:
        self.ik = ik
        self.ids = tuple(sorted(OBJECTS))
        if ik:
            from replay.kinematics import load_robot

            self.robot = load_robot("panda")
            self.columns = {
                **self.columns,
                "robot/joints": (self.robot.joint_names, ("rad",) * len(self.robot.joint_names)),
            }

    def _ik(self, ee: np.ndarray, q0: np.ndarray) -> np.ndarray:
        if not self.ik:
            return q0
        return self.robot.ik_position(_to_base(ee), q0=q0, max_iter=15, tol=1e-5, restarts=0).q

    def reset(self, ctx: Context) -> WorldState:
        q = np.zeros(7)
        if self.ik:
            q = self.robot.ik_position(_to_base(np.array(ROBOT_HOME))).q
        objs = {k: np.array(v, dtype=float) for k, v in OBJECTS.items()}
        return WorldState(
            EPOCH_NS,
            np.array(HAND_REST, dtype=float),
            np.array(ROBOT_HOME, dtype=float),
            q,
            objs,
            {k: "" for k in OBJECTS},
            events=(Event(EPOCH_NS, "trial_start", {}),),
        )

    def observe(self, state: WorldState) -> Observation:
        quat = [0.0, 0.0, 0.0, 1.0]
        holding = any(h == "robot" for h in state.holder.values())
        idx = {k: float(i) for i, k in enumerate(self.ids)}
        values = {
            "hand/pose": np.array([*state.hand, *quat]),
            "robot/ee_pose": np.array([*state.ee, *quat]),
            "robot/gripper": np.array([1.0 if holding else 0.0]),
            "container/busy": np.array([1.0 if state.placing else 0.0]),
            "objects/taken": np.array([0.0 if state.holder[k] == "" else 1.0 for k in self.ids]),
            "truth/human_target": np.array([idx.get(state.human_target, -1.0)]),
            "truth/robot_target": np.array([idx.get(state.robot_target, -1.0)]),
            "truth/human_phase": np.array([float(PHASES.index(state.human_phase))]),
            "truth/robot_phase": np.array([float(PHASES.index(state.robot_phase))]),
            **{f"objects/{k}/pose": np.array([*state.objects[k], *quat]) for k in self.ids},
        }
        if self.ik:
            values["robot/joints"] = state.q.copy()
        return Observation(state.t_ns, values, {k: state.t_ns for k in values})

    def step(self, state: WorldState, command: Command, human: HandAction, dt_ns: int) -> WorldState:
        t = state.t_ns + dt_ns
        events = list(state.events)
        objects = {k: v.copy() for k, v in state.objects.items()}
        holder = dict(state.holder)
        placing = state.placing
        hand = np.asarray(human.position, dtype=float)
        # the person: a grasp takes the object if it is still on the table
        h_target = human.target
        if h_target and h_target != state.human_target:
            before = state.human_target
            mind = bool(before) and holder.get(before) == "" and state.human_phase == "reach"
            kind, data = (
                ("change_of_mind", {"from": before, "object": h_target})
                if mind
                else ("target", {"object": h_target})
            )
            events.append(Event(t, kind, data))
        if human.phase == "grasp" and h_target and holder[h_target] == "":
            if np.linalg.norm(hand - objects[h_target]) < 2 * GRASP_RADIUS:
                holder[h_target] = "human"
                events.append(Event(t, "grasp", {"by": "human", "object": h_target}))
        if human.phase == "place" and placing == "":
            placing = "human"
        held_h = [k for k, h in holder.items() if h == "human"]
        if human.phase != "place" and placing == "human":
            for k in held_h:
                holder[k] = "container"
                objects[k] = np.array(CONTAINER) + np.array(
                    [0.0, 0.0, 0.02 * sum(h == "container" for h in holder.values())]
                )
                events.append(Event(t, "place", {"by": "human", "object": k}))
            placing, held_h = "", []
        for k in held_h:
            objects[k] = hand.copy()
        # the robot
        ee, phase, until = state.ee.copy(), state.robot_phase, state.robot_until
        r_target = command.target_id if command.mode == "reach" else ""
        held_r = [k for k, h in holder.items() if h == "robot"]
        if phase == "grasp" and t >= until:
            phase = "carry"
        elif phase == "place" and t >= until:
            for k in held_r:
                holder[k] = "container"
                objects[k] = np.array(CONTAINER) + np.array(
                    [0.0, 0.0, 0.02 * sum(h == "container" for h in holder.values())]
                )
                events.append(Event(t, "place", {"by": "robot", "object": k}))
            held_r, placing, phase = [], "", "return"
        if phase not in ("grasp", "place"):
            v = np.asarray(command.twist[:3], dtype=float)
            speed = float(np.linalg.norm(v))
            if speed > MAX_EE_SPEED:
                v = v * (MAX_EE_SPEED / speed)
            moving = speed > 1e-3
            if held_r and np.linalg.norm(ee - np.array(CONTAINER)) < PLACE_RADIUS:
                if placing == "":
                    placing, phase, until = "robot", "place", t + int(ROBOT_PLACE_S * 1e9)
                else:
                    phase = "wait"  # the person is placing
                v = np.zeros(3)
            elif (
                r_target
                and holder.get(r_target) == ""
                and np.linalg.norm(ee - objects[r_target]) < GRASP_RADIUS
            ):
                holder[r_target] = "robot"
                held_r = [r_target]
                events.append(Event(t, "grasp", {"by": "robot", "object": r_target}))
                phase, until, v = "grasp", t + int(ROBOT_GRASP_S * 1e9), np.zeros(3)
            elif phase != "place":
                phase = "carry" if held_r else ("reach" if r_target else ("return" if moving else "wait"))
            ee = ee + v * (dt_ns / 1e9)
        for k in held_r:
            objects[k] = ee.copy()
        q = self._ik(ee, state.q)
        return replace(
            state,
            t_ns=t,
            hand=hand,
            ee=ee,
            q=q,
            objects=objects,
            holder=holder,
            robot_phase=phase,
            robot_until=until,
            robot_target=r_target,
            human_phase=human.phase,
            human_target=h_target,
            placing=placing,
            events=tuple(events),
        )

    def done(self, state: WorldState) -> bool:
        return all(h == "container" for h in state.holder.values())

    def events(self, state: WorldState) -> tuple:
        end = () if not self.done(state) else (Event(state.t_ns, "trial_end", {}),)
        return state.events + end


def session_trial(metadata: dict) -> tuple[int, int]:
    """(trial, block): which of the participant's condition blocks this run is (0 for the first).

    In closed loop the job's pipeline is ``metadata["closed_loop_pipeline"]``; its place in the
    participant's ``condition_order`` is the block. Under the k-th condition, trial t is the
    participant's own trial of that block, drawn afresh (the human's generator is seeded with
    the block): the same trial number under the two conditions is not the same draw of the
    person's randomness. The participant's style (``participant_style``) is the same in both.
    Without the key (synthesis, older callers) the block is 0: the log's own trial."""
    trial = int(metadata.get("trial", 1))
    pipeline = metadata.get("closed_loop_pipeline")
    order = list(metadata.get("condition_order") or [])
    block = order.index(pipeline) if pipeline in order else 0
    return trial, block


def closed_loop_setup(metadata: dict, seed: int) -> tuple[PickAndPlaceWorld, PickAndPlaceHuman, dict]:
    """The world, the participant and trial of ``metadata`` (their own seed is the log's; the
    block of ``session_trial``; the partner settings of ``metadata["partner"]``), and the task."""
    task = dict(metadata.get("scenario_description") or task_description())
    participant = int(metadata.get("participant", 1))
    trial, block = session_trial(metadata)
    base_seed = int(metadata.get("seed", 0))
    human = PickAndPlaceHuman(
        participant,
        trial,
        base_seed,
        {k: tuple(v) for k, v in task["objects"].items()},
        tuple(task.get("container", CONTAINER)),
        tuple(task.get("hand_rest", HAND_REST)),
        partner=metadata.get("partner") or {},
        block=block,
    )
    return PickAndPlaceWorld(), human, task


def synthesize(
    participant: int = 1,
    trial: int = 1,
    seed: int = 0,
    condition: str = "",
    partner: dict[str, float] | None = None,
    ik: bool = True,
) -> Log:
    """One trial with the study's robot (``condition``: ``anticipatory`` (default),
    ``non-anticipatory``, or ``counterbalanced``: the participant's first condition by id parity,
    odd ids anticipatory first), as the world's log with the metadata a re-simulation needs.
    ``partner``: multipliers of the population's partner settings (``PARTNER_KNOBS``; None or {}
    the defaults), kept in ``metadata["partner"]`` when given."""
    from replay.engine import run_closed_loop
    from replay.pipelines import make_pipeline

    partner = check_partner(partner)
    order = list(CONDITIONS) if participant % 2 else list(CONDITIONS)[::-1]
    cond = order[0] if condition == "counterbalanced" else (condition or "anticipatory")
    if cond not in CONDITIONS:
        raise ValueError(f"unknown pick-and-place condition {cond!r}; known: {', '.join(CONDITIONS)}")
    meta = {
        "log_id": f"pick-and-place-p{participant:02d}-t{trial:03d}",
        "scenario": "pick-and-place",
        "participant": participant,
        "trial": trial,
        "condition": cond,
        # counterbalanced by participant id parity: odd ids meet anticipation first
        "condition_order": [CONDITIONS[c] for c in order],
        "seed": seed,
        "robot": "panda",
        "scenario_description": task_description(),
        **({"partner": partner} if partner else {}),
    }
    world, human, task = closed_loop_setup(meta, seed)
    world.ik = ik and world.ik
    run = run_closed_loop(
        world, human, make_pipeline(CONDITIONS[cond]), task, RATE_HZ, seed=seed, max_s=MAX_S, metadata=meta
    )
    return Log.from_streams(list(run.world.streams.values()), list(run.world.events), metadata=meta)


#: the streams a re-simulation is compared with the recording on (``replay fidelity``): the hand,
#: the end effector and the objects, each a position (m, world frame); the study records no force
FIDELITY = {
    "hand/pose": 3,
    "robot/ee_pose": 3,
    **{f"objects/{k}/pose": 3 for k in sorted(OBJECTS)},
}


def _recorded_pipeline(metadata: dict) -> str:
    """The robot's pipeline in a synthesised trial: the one its condition names."""
    return CONDITIONS.get(str(metadata.get("condition") or "anticipatory"), "")


#: the scenario as the registry knows it (entry point ``hrc_replay.scenarios``, name "pick-and-place")
SCENARIO = registry.Scenario(
    "pick-and-place",
    "a person and a Panda pick three objects into a shared container; DNF robot (issue #6)",
    synthesize,
    closed_loop_setup,
    rate_hz=RATE_HZ,
    max_s=MAX_S,
    partner=dict(PARTNER_KNOBS),  # the knobs a study's sensitivity grid may set
    fit_partner="replay.studies.pick_and_place.fit:fit",  # imported when first used
    hand_over="replay.studies.pick_and_place.handover:hand_over",
    fidelity=dict(FIDELITY),
    recorded_pipeline=_recorded_pipeline,
)
