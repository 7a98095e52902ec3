"""Co-manipulation (issue #5): a human and a UR5 carry a 2.5 kg box between parking locations.

The layout and scenarios are in ``layout`` (and the study's ``layout.toml``), the
world (box, sensors, display rules, ground truth) in ``world``, the synthetic
participant in ``human``, the robot in ``replay.pipelines.comanipulation``.

``synthesize`` makes one trial as a log: the physics at 1 kHz (wrenches at 1 kHz), the robot's
controller at 125 Hz holding its command (zero-order hold); ``closed_loop_setup`` gives the
world, human and scenario to re-simulate a log's trial with ``replay.engine.run_closed_loop``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from replay import scenarios as registry
from replay.log import EPOCH_NS, POSE_COLUMNS, POSE_UNITS, TWIST_COLUMNS, TWIST_UNITS, Event, Log, Stream
from replay.pipelines.base import Context

from .human import (
    EXPOSURES_PER_TRIAL,
    PARTNER_KNOBS,
    ComanipHuman,
    adaptation_state,
    check_partner,
    participant_params,
)
from .layout import Scenario, load_layout, scenario_for_trial
from .world import (  # noqa: F401 - the world's names, re-exported
    AGREE_M,
    COLUMNS,
    CONTROL_DT_NS,
    CONTROL_HZ,
    MAX_S,
    NEAR_M,
    PARK_M,
    PHYSICS_DT_NS,
    ComanipWorld,
    WorldState,
    pattern_truth,
    truth_segments,
)

# -- trials as logs ---------------------------------------------------------------------------


def parse_condition(condition: str) -> tuple[str, str, dict[str, Any]]:
    """(phase, robot pipeline, its parameters) from a condition string.

    "" or "training": a training trial, the robot ``comanip-unyielding`` toward the scenario's
    robot target. "test:<pipeline>" or a pipeline name: a testing trial with that robot;
    parameters may follow as ":key=value,key=value" (e.g. "test:comanip-ml:model=m.skops,vote=5").
    """
    c = condition.strip()
    if c in ("", "training", "train"):
        return "training", "comanip-unyielding", {}
    if c.startswith("test:"):
        c = c[len("test:") :]
    name, _, rest = c.partition(":")
    from replay.pipelines.registry import parse_params

    try:
        params = parse_params([item for item in rest.split(",") if item])
    except ValueError as exc:
        raise ValueError(f"condition {condition!r}: {exc}") from None
    return "testing", name.strip(), params


def _setup(
    phase: str, scenario: Scenario, participant: int, seed: int, trial: int, partner: dict[str, float] | None
):
    """The world, the human (the cohort's participant, adapted by its earlier trials) and the
    scenario description. Training and testing participants are different people (the study's
    8 and 20): ``participant_params`` draws them from separate cohorts."""
    layout = load_layout()
    world = ComanipWorld(layout, scenario)
    params = participant_params(participant, seed, phase, partner)
    # the person's k-th trial of the block: its earlier (sub-)tasks are its exposures
    c = adaptation_state(EXPOSURES_PER_TRIAL[phase] * (max(1, trial) - 1), params.learn_rate)
    human = ComanipHuman(params, layout.locations[phase], compensation=c)
    return world, human, layout.description(scenario)


def closed_loop_setup(metadata: dict, seed: int = 0) -> tuple[ComanipWorld, ComanipHuman, dict[str, Any]]:
    """The world, human model and scenario description that re-simulate a comanipulation log's
    trial: ``run_closed_loop(world, human, pipeline, scenario, rate_hz=125.0, seed=...,
    max_s=scenario["time_limit_s"] + 1, metadata=metadata)``.

    The participant's parameters are drawn from the log's participant, phase and synthesis seed
    (``metadata["seed"]``; ``seed`` when the metadata has none) with the partner overrides of
    ``metadata["partner"]``, so it is the same synthetic person; its adaptation state follows
    the log's trial; the run's own noise comes from run_closed_loop's seed, mixed with the trial.
    """
    desc = metadata.get("scenario_description", {})
    sid = metadata.get("scenario_id") or desc.get("scenario_id")
    layout = load_layout()
    if sid:
        if sid not in layout.scenarios:
            raise ValueError(f"unknown comanipulation scenario {sid!r}; known: {', '.join(layout.scenarios)}")
        scenario = layout.scenarios[sid]
    else:
        phase, _, _ = parse_condition(str(metadata.get("condition", "")))
        scenario = scenario_for_trial(phase, int(metadata.get("trial", 1)))
    participant = int(metadata.get("participant", 1))
    trial = int(metadata.get("trial", 1))
    partner = metadata.get("partner") or {}
    return _setup(scenario.phase, scenario, participant, int(metadata.get("seed", seed)), trial, partner)


def _log_id(participant: int, trial: int, phase: str, pipeline: str) -> str:
    tag = "train" if phase == "training" else "test-" + pipeline.removeprefix("comanip-")
    return f"comanip-p{participant:02d}-{tag}-t{trial:02d}"


def synthesize(
    participant: int = 1,
    trial: int = 1,
    seed: int = 0,
    condition: str = "",
    partner: dict[str, float] | None = None,
) -> Log:
    """One trial as a log (see ``parse_condition`` for ``condition``; ``"plan"`` gives a testing
    trial's plan only, the start pose and the metadata ``closed_loop_setup`` needs).

    ``partner``: multipliers of the person's population values (``PARTNER_KNOBS``: adaptation,
    stiffness, reaction; 1.0 = default); a non-empty one is kept as ``metadata["partner"]``.

    Streams: ``human/wrench`` and ``robot/wrench`` at 1 kHz; at 125 Hz ``object/pose``,
    ``object/twist``, ``robot/cmd_twist``, ``robot/target`` (x y z, NaN without a target),
    ``robot/active_wrench`` (the robot's own active wrench F_R as its controller commands it, the
    attractive field and any extra damping, torques about the box centre from the robot
    handle's lever arm; exact: a controller's value, not a measurement; ``robot/wrench`` is the
    wrist sensor's reading),
    ``task/target`` and ``truth/pattern``. Ground-truth segments come from the latter.
    """
    from replay.pipelines import make_pipeline

    plan = condition.strip() == "plan"
    phase, pipe_name, pipe_params = parse_condition("test:comanip-passive" if plan else condition)
    scenario = scenario_for_trial(phase, trial)
    knobs = check_partner(partner)
    world, human, desc = _setup(phase, scenario, participant, seed, trial, knobs)
    extra = {"partner": dict(knobs)} if knobs else {}
    pipeline = make_pipeline(pipe_name, **pipe_params)
    cond = "training" if phase == "training" else f"test:{pipe_name}"
    if plan:  # the testing trial's plan only: what a closed-loop comparison re-simulates from
        meta = {
            "log_id": _log_id(participant, trial, phase, "plan"),
            "scenario": "comanipulation",
            "participant": participant,
            "trial": trial,
            "condition": "plan",
            "scenario_id": scenario.id,
            "seed": seed,
            "human_model": human.params.to_json(),
            "scenario_description": desc,
            **extra,
        }
        start = np.array([[*desc["start"], 0.0, 0.0, 0.0, 1.0]])
        pose = Stream("object/pose", np.array([EPOCH_NS]), start, POSE_COLUMNS, POSE_UNITS, "world")
        return Log.from_streams(
            [pose], [Event(EPOCH_NS, "trial_start", {"scenario_id": scenario.id})], metadata=meta
        )
    meta = {
        "log_id": _log_id(participant, trial, phase, pipe_name),
        "scenario": "comanipulation",
        "participant": participant,
        "trial": trial,
        "condition": cond,
        "scenario_id": scenario.id,
        "seed": seed,
        "pipeline": pipe_name,
        "pipeline_params": dict(pipe_params),
        "human_model": human.params.to_json(),
        "human_adaptation": human.compensation,
        "scenario_description": desc,
        **extra,
    }
    ctx = Context(
        desc, meta, np.random.default_rng([seed, participant, trial, 0 if phase == "training" else 1]),
        CONTROL_DT_NS,
    )  # fmt: skip
    state = world.reset(ctx)
    human.reset(ctx)
    pipeline.reset(ctx)
    sub = CONTROL_DT_NS // PHYSICS_DT_NS
    fast_t: list[int] = []
    fast_h: list[list[float]] = []
    fast_r: list[list[float]] = []
    slow_t: list[int] = []
    slow: dict[str, list] = {k: [] for k in ("object/pose", "object/twist", "task/target", "truth/pattern")}
    cmd_twist: list[np.ndarray] = []
    cmd_target: list[np.ndarray] = []
    cmd_wrench: list[list[float]] = []
    rx, ry, rz = world.lever_r
    while True:
        h, r = world.sense(state)
        obs = world.observation(state, h, r)
        fast_t.append(state.t_ns)
        fast_h.append(h)
        fast_r.append(r)
        slow_t.append(state.t_ns)
        for k in slow:
            slow[k].append(obs.values[k])
        _, cmd = pipeline.step(state.t_ns, obs)
        cmd_twist.append(cmd.twist)
        cmd_target.append(cmd.target)
        wx, wy = float(cmd.wrench[0]), float(cmd.wrench[1])
        cmd_wrench.append([wx, wy, 0.0, -rz * wy, rz * wx, rx * wy - ry * wx])
        if world.done(state):
            break
        for j in range(sub):
            if j:
                h, r = world.sense(state)
                fast_t.append(state.t_ns)
                fast_h.append(h)
                fast_r.append(r)
            action = human.respond(
                state.t_ns, state.x, state.y, state.vx, state.vy, world.shown_target(state)
            )
            state = world.step(state, cmd, action, PHYSICS_DT_NS)
    tf, ts = np.array(fast_t, dtype=np.int64), np.array(slow_t, dtype=np.int64)
    streams = [
        Stream("human/wrench", tf, np.array(fast_h), *COLUMNS["human/wrench"]),
        Stream("robot/wrench", tf, np.array(fast_r), *COLUMNS["robot/wrench"]),
        Stream("robot/cmd_twist", ts, np.stack(cmd_twist), TWIST_COLUMNS, TWIST_UNITS, "world"),
        Stream("robot/target", ts, np.stack(cmd_target), ("x", "y", "z"), ("m",) * 3, "world"),
        Stream("robot/active_wrench", ts, np.array(cmd_wrench), *COLUMNS["robot/wrench"]),
    ]
    streams += [Stream(k, ts, np.stack(v), *COLUMNS[k]) for k, v in slow.items()]
    truth = np.stack(slow["truth/pattern"])[:, 0]
    segments = truth_segments(ts, truth)
    return Log.from_streams(streams, world.events(state), segments, meta)


#: the scenario as the registry knows it (entry point ``hrc_replay.scenarios``, name "comanipulation")
SCENARIO = registry.Scenario(
    "comanipulation",
    "a human and a UR5 carry a box between parking locations (WH/CD/CP; issue #5)",
    synthesize,
    closed_loop_setup,
    rate_hz=CONTROL_HZ,
    max_s=MAX_S,
    partner=dict(PARTNER_KNOBS),
    fit_partner="replay.studies.comanipulation.fit:fit",  # imported when first used
    hand_over="replay.studies.comanipulation.handover:hand_over",
    # the box's position (m) and the human's force on its handle (N), world frame
    fidelity={"object/pose": 3, "human/wrench": 3},
    recorded_pipeline=lambda metadata: str(metadata.get("pipeline") or ""),  # synthesize records it
)
