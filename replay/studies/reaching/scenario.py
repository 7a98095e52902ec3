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

import numpy as np

from replay import scenarios as registry
from replay.log import EPOCH_NS, POSE_COLUMNS, POSE_UNITS, Event, Log, Stream, object_pose_stream
from replay.motion import reach_path

from .human import (  # noqa: F401 (the task's names, as they were before the split)
    DEFAULT_OBJECTS,
    GRASP_RADIUS,
    HAND_REST,
    PARTNER,
    ROBOT_HOME,
    YIELD_M,
    HandTarget,
    ReachingHuman,
    Style,
    TrialPlan,
    participant_style,
    partner_knobs,
    plan_trial,
)
from .world import ReachingWorld, WorldState  # noqa: F401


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


#: the scenario as the registry knows it (entry point ``hrc_replay.scenarios``, name "reaching")
SCENARIO = registry.Scenario(
    "reaching",
    "a hand reaching for one of three objects on a table (minimum jerk)",
    synthesize,
    closed_loop_setup,
    partner=PARTNER,
    fit_partner="replay.studies.reaching.fit:fit",  # imported when first used
    hand_over="replay.studies.reaching.handover:hand_over",
    fidelity={"hand/pose": 3},
    recorded_pipeline="still",  # the synthesised trials have no robot: it stays at its home
)
