"""A table with objects and a hand that reaches for one of them: the first scenario.

World frame: origin at the table centre, x along the table edge, y toward the robot's
side, z up (m). The person sits at y < 0, the robot at y > 0. Objects stand in a row at
y = 0. A reach is a minimum-jerk movement (Flash & Hogan 1985) from the hand's rest
position to the target with a lateral bow (``curvature``, m at mid-reach) and sensor
noise; with probability ``p_change`` the person changes their mind part-way, modelled
by superposing a second minimum-jerk movement from the first target to the new one
(Flash & Henis 1991). Each synthetic participant draws their own speed, curvature, noise
and changes of mind from the participant seed, so trials of one person look alike.

``synthesize`` writes one trial as canonical streams (``hand/pose``, one
``objects/<id>/pose`` per object) with events ``target`` (the true target) and
``change_of_mind``. ``ReachingWorld`` and ``ReachingHuman`` are the same task in closed
loop: the robot moves by the commanded twist and may take an object first, and the human
then turns to another.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from replay import scenarios as registry
from replay.log import EPOCH_NS, POSE_COLUMNS, POSE_UNITS, Event, Log, Stream, object_pose_stream
from replay.motion import reach_path
from replay.pipelines.base import Command, Context, Observation

DEFAULT_OBJECTS = {"A": (-0.2, 0.0, 0.05), "B": (0.0, 0.0, 0.05), "C": (0.2, 0.0, 0.05)}
HAND_REST = (0.0, -0.35, 0.05)
ROBOT_HOME = (0.0, 0.45, 0.15)
GRASP_RADIUS = 0.02  # m: an object is taken when a hand or gripper comes this close
YIELD_M = 0.08  # m: the person turns to another object when the robot comes this close to theirs
#: the simulated partner's knobs (multipliers of the population's values), for a study's sensitivity grid
PARTNER = {
    "speed": "reach speed, a multiplier of the participant's drawn reach duration (0.7-1.3 s) inverted",
    "yield_distance": f"how near the robot may come to the object before the person turns ({YIELD_M} m x)",
}


def partner_knobs(partner: dict | None) -> dict[str, float]:
    """The knobs with their defaults filled in; an unknown knob is a ValueError naming the known ones."""
    given = dict(partner or {})
    unknown = sorted(set(given) - set(PARTNER))
    if unknown:
        raise ValueError(f"reaching has no partner knob {unknown[0]!r} (its knobs: {', '.join(PARTNER)})")
    return {k: float(given.get(k, 1.0)) for k in PARTNER}


@dataclass(frozen=True)
class Style:
    """How one synthetic participant reaches."""

    duration_s: float  # of one reach
    curvature: float  # m, lateral bow at mid-reach
    noise_m: float  # position noise (std, m)
    p_change: float  # probability of a change of mind in a trial


def participant_style(participant: int, seed: int = 0, speed: float = 1.0) -> Style:
    """The participant's style; ``speed`` (a partner knob) divides the drawn reach duration."""
    rng = np.random.default_rng([seed, participant, 0xBEEF])
    return Style(
        duration_s=float(rng.uniform(0.7, 1.3)) / speed,
        curvature=float(rng.uniform(-0.05, 0.05)),
        noise_m=float(rng.uniform(0.0005, 0.002)),
        p_change=float(rng.uniform(0.1, 0.4)),
    )


@dataclass(frozen=True)
class TrialPlan:
    target: str
    changed_to: str | None
    change_at_s: float
    start_s: float


def plan_trial(rng: np.random.Generator, style: Style, objects: dict) -> TrialPlan:
    ids = sorted(objects)
    target = ids[int(rng.integers(len(ids)))]
    changed = None
    if rng.random() < style.p_change and len(ids) > 1:
        others = [i for i in ids if i != target]
        changed = others[int(rng.integers(len(others)))]
    return TrialPlan(
        target, changed, float(rng.uniform(0.3, 0.6)) * style.duration_s, float(rng.uniform(0.3, 0.6))
    )


def synthesize(
    participant: int = 1,
    trial: int = 1,
    seed: int = 0,
    condition: str = "",
    objects: dict | None = None,
    hand_hz: float = 120.0,
    hold_s: float = 0.5,
    partner: dict | None = None,
) -> Log:
    """One trial: rest, reach (perhaps changing target), hold at the object; ``partner`` sets the
    knobs of :data:`PARTNER`."""
    objects = dict(objects or DEFAULT_OBJECTS)
    knobs = partner_knobs(partner)
    style = participant_style(participant, seed, knobs["speed"])
    rng = np.random.default_rng([seed, participant, trial])
    plan = plan_trial(rng, style, objects)
    total = plan.start_s + style.duration_s + hold_s + (style.duration_s * 0.6 if plan.changed_to else 0)
    n = int(round(total * hand_hz)) + 1
    t_s = np.arange(n) / hand_hz
    rest = np.array(HAND_REST)
    first = np.array(objects[plan.target], dtype=float)
    pos = reach_path(t_s, rest, first, plan.start_s, style.duration_s, style.curvature)
    events = [Event(EPOCH_NS + int(plan.start_s * 1e9), "target", {"object": plan.target})]
    final = plan.target
    if plan.changed_to:
        t_c = plan.start_s + plan.change_at_s
        second = np.array(objects[plan.changed_to], dtype=float)
        # superposition: a second movement, from the first goal to the new one, starts at t_c
        pos = pos + (reach_path(t_s, first, second, t_c, 0.8 * style.duration_s, 0.0) - first)
        events.append(
            Event(
                EPOCH_NS + int(t_c * 1e9), "change_of_mind", {"from": plan.target, "object": plan.changed_to}
            )
        )
        final = plan.changed_to
    pos = pos + rng.normal(0, style.noise_m, size=pos.shape)
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    t_ns = EPOCH_NS + np.round(t_s * 1e9).astype(np.int64)
    streams = [
        Stream("hand/pose", t_ns, np.concatenate([pos, quat], axis=1), POSE_COLUMNS, POSE_UNITS, "world")
    ]
    t_obj = t_ns[:: max(1, int(hand_hz // 10))]  # objects are static: 10 Hz is plenty
    for oid, xyz in sorted(objects.items()):
        v = np.tile([*xyz, 0.0, 0.0, 0.0, 1.0], (len(t_obj), 1))
        streams.append(Stream(object_pose_stream(oid), t_obj, v, POSE_COLUMNS, POSE_UNITS, "world"))
    events.append(Event(int(t_ns[-1]), "trial_end", {"object": final}))
    meta = {
        "log_id": f"reaching-p{participant:02d}-t{trial:03d}",
        "scenario": "reaching",
        "participant": participant,
        "trial": trial,
        "condition": condition,
        "seed": seed,
        "scenario_description": {
            "objects": {k: list(v) for k, v in sorted(objects.items())},
            "robot_home": list(ROBOT_HOME),
        },
        **({"partner": dict(partner)} if partner else {}),
    }
    return Log.from_streams(streams, events, metadata=meta)


# -- closed loop --------------------------------------------------------------------------


@dataclass(frozen=True)
class WorldState:
    """A copyable value: time, hand and end-effector positions (m), objects still on the table."""

    t_ns: int
    hand: tuple[float, float, float]
    ee: tuple[float, float, float]
    remaining: tuple[str, ...]
    taken_by: tuple[tuple[str, str], ...] = ()  # (object, "human" | "robot")
    events: tuple[Event, ...] = ()


@dataclass(frozen=True)
class HandTarget:
    """The human's action: where the hand is at this tick (m, world frame)."""

    position: np.ndarray
    target: str | None


class ReachingWorld:
    """Objects on a table, a hand moved by the human model, an end effector moved by the twist."""

    columns = {
        "hand/pose": (POSE_COLUMNS, POSE_UNITS, "world"),
        "robot/ee_pose": (POSE_COLUMNS, POSE_UNITS, "world"),
    }

    def __init__(self, objects: dict | None = None, noise_m: float = 0.0) -> None:
        self.objects = dict(objects or DEFAULT_OBJECTS)
        self.noise_m = noise_m

    def reset(self, ctx: Context) -> WorldState:
        self.rng = ctx.rng
        return WorldState(EPOCH_NS, HAND_REST, ROBOT_HOME, tuple(sorted(self.objects)))

    def observe(self, state: WorldState) -> Observation:
        q = [0.0, 0.0, 0.0, 1.0]
        hand = np.array([*state.hand, *q])
        if self.noise_m:
            hand[:3] += self.rng.normal(0, self.noise_m, 3)
        values = {"hand/pose": hand, "robot/ee_pose": np.array([*state.ee, *q])}
        return Observation(state.t_ns, values, {k: state.t_ns for k in values})

    def step(self, state: WorldState, command: Command, human: HandTarget, dt_ns: int) -> WorldState:
        ee = np.array(state.ee) + command.twist[:3] * (dt_ns / 1e9)
        hand = np.asarray(human.position, dtype=float)
        remaining, taken, events = list(state.remaining), list(state.taken_by), list(state.events)
        t = state.t_ns + dt_ns
        for who, p in (("robot", ee), ("human", hand)):  # the robot's grasp is checked first
            for oid in list(remaining):
                if np.linalg.norm(p - np.array(self.objects[oid])) < GRASP_RADIUS:
                    remaining.remove(oid)
                    taken.append((oid, who))
                    events.append(Event(t, "taken", {"object": oid, "by": who}))
        return replace(
            state,
            t_ns=t,
            hand=tuple(hand),
            ee=tuple(ee),
            remaining=tuple(remaining),
            taken_by=tuple(taken),
            events=tuple(events),
        )

    def done(self, state: WorldState) -> bool:
        return any(who == "human" for _, who in state.taken_by) or not state.remaining

    def events(self, state: WorldState) -> tuple[Event, ...]:
        return state.events


@dataclass
class ReachingHuman:
    """Reaches for a chosen object; turns to another when the robot gets within ``yield_m`` of it first."""

    participant: int = 1
    seed: int = 0
    yield_m: float = YIELD_M
    objects: dict = field(default_factory=lambda: dict(DEFAULT_OBJECTS))
    speed: float = 1.0  # the partner knob: a multiplier of the reach speed

    def reset(self, ctx: Context) -> None:
        self.style = participant_style(self.participant, self.seed, self.speed)
        self.rng = ctx.rng
        self.target = sorted(self.objects)[int(self.rng.integers(len(self.objects)))]
        self.start_pos = np.array(HAND_REST)
        self.t_start = None
        self.pos = np.array(HAND_REST)

    def act(self, t_ns: int, obs: Observation) -> HandTarget:
        t = t_ns / 1e9
        if self.t_start is None:
            self.t_start = t + 0.3
        ee = obs.get("robot/ee_pose")
        goal = np.array(self.objects[self.target])
        if ee is not None and np.linalg.norm(ee[:3] - goal) < self.yield_m:
            others = [o for o in sorted(self.objects) if o != self.target]
            if others:  # the robot is about to take it: re-plan from where the hand is
                self.target = min(others, key=lambda o: np.linalg.norm(np.array(self.objects[o]) - self.pos))
                self.start_pos, self.t_start = self.pos.copy(), t
                goal = np.array(self.objects[self.target])
        self.pos = reach_path(
            np.array([t]), self.start_pos, goal, self.t_start, self.style.duration_s, self.style.curvature
        )[0]
        return HandTarget(self.pos.copy(), self.target)


def closed_loop_setup(metadata: dict, seed: int) -> tuple[ReachingWorld, ReachingHuman, dict]:
    """The world, the participant (from ``metadata["participant"]``, seeded with ``seed``) and the
    task description (objects in m, the robot's home) that re-simulate a reaching log."""
    task = dict(metadata.get("scenario_description") or {})
    task.setdefault("objects", {k: list(v) for k, v in DEFAULT_OBJECTS.items()})
    task.setdefault("robot_home", list(ROBOT_HOME))
    objects = {k: tuple(v) for k, v in task["objects"].items()}
    knobs = partner_knobs(metadata.get("partner"))
    human = ReachingHuman(
        int(metadata.get("participant", 1)),
        seed,
        yield_m=YIELD_M * knobs["yield_distance"],
        objects=dict(objects),
        speed=knobs["speed"],
    )
    return ReachingWorld(objects), human, task


def _fit(trials: list[tuple[str, Log]]) -> tuple[dict, dict[str, float]]:
    """The reaching person fitted to recorded trials (``replay.studies.reaching.fit``)."""
    from .fit import fit

    return fit(trials)


#: the scenario as the registry knows it (entry point ``hrc_replay.scenarios``, name "reaching")
SCENARIO = registry.Scenario(
    "reaching",
    "a hand reaching for one of three objects on a table (minimum jerk)",
    synthesize,
    closed_loop_setup,
    partner=PARTNER,
    fit_partner=_fit,
)
