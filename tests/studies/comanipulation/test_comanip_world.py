"""The co-manipulation world, the human model, ground truth and synthesised logs (issue #5)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from replay.engine import run_closed_loop
from replay.log import Log
from replay.pipelines import Command, make_pipeline
from replay.pipelines.admittance import DEFAULT_WORKSPACE
from replay.pipelines.base import Context
from replay.scenarios import scenarios, synthesize_logs
from replay.studies.comanipulation.human import HumanAction, participant_params
from replay.studies.comanipulation.layout import (
    PATTERNS,
    load_layout,
    scenario_for_trial,
)
from replay.studies.comanipulation.scenario import (
    CONTROL_DT_NS,
    ComanipWorld,
    closed_loop_setup,
    parse_condition,
    pattern_truth,
    synthesize,
    truth_segments,
)

LAYOUT = load_layout()
DT = CONTROL_DT_NS


def ctx(seed: int = 0) -> Context:
    return Context({}, {}, np.random.default_rng(seed), DT)


def still(target: int = -1) -> HumanAction:
    return HumanAction(0.0, 0.0, 0.0, 0.0, target, 0.0, 0.0)


def toward(state, xy, speed=0.2) -> Command:
    """A twist that moves the box straight toward ``xy`` at ``speed`` without overshooting."""
    dx, dy = xy[0] - state.x, xy[1] - state.y
    d = math.hypot(dx, dy)
    v = min(speed, d / (DT * 1e-9)) / d if d > 0 else 0.0
    return Command(twist=np.array([dx * v, dy * v, 0, 0, 0, 0]))


def drive(world, state, xy, until, speed=0.2, limit=4000):
    for _ in range(limit):
        if until(state):
            return state
        state = world.step(state, toward(state, xy, speed), still(), DT)
    raise AssertionError("the condition never held")


def kinds(state, kind):
    return [e for e in state.events if e.kind == kind]


# -- layout ---------------------------------------------------------------------------------


def test_layout_file_names_the_study_and_matches_the_controller_default():
    assert LAYOUT.workspace == DEFAULT_WORKSPACE
    assert set("ABCDEF") | {"S"} == set(LAYOUT.locations["training"])
    assert {"A", "B", "C", "D", "A_1", "B_1", "C_1", "D_1", "L", "M", "N", "S"} == set(
        LAYOUT.locations["testing"]
    )
    assert [f"Tr-S{i}" for i in range(1, 17)] == [s for s in LAYOUT.scenarios if s.startswith("Tr")]
    assert [f"Ts-S{i}" for i in range(1, 6)] == [s for s in LAYOUT.scenarios if s.startswith("Ts")]
    x0, x1, y0, y1 = LAYOUT.workspace
    for locs in LAYOUT.locations.values():
        for x, y, z in locs.values():  # inside the workspace, within a UR5's reach from the handle
            assert x0 <= x <= x1 and y0 <= y <= y1
            assert (
                math.dist((x - LAYOUT.handle_offset_m, y, z + LAYOUT.handle_height_m), (0, 0, 0.089)) < 0.85
            )
    for sid in ("Ts-S1", "Ts-S2", "Ts-S3", "Ts-S4", "Ts-S5"):
        assert len(LAYOUT.scenarios[sid].subtasks) == 4
    assert scenario_for_trial("training", 7).id == "Tr-S7" == scenario_for_trial("training", 23).id
    assert scenario_for_trial("testing", 10).id == "Ts-S5"
    with pytest.raises(ValueError, match="1..32"):
        scenario_for_trial("training", 33)


def test_every_target_appears_farther_than_its_switch_radius():
    """Along straight paths, a displayed target is never already within its switch radius when it
    appears (a scenario that skips a target by construction would be a broken scenario)."""
    for s in LAYOUT.scenarios.values():
        locs = LAYOUT.locations[s.phase]
        here = np.array(locs["S"][:2])
        for st in s.subtasks:
            for i, name in enumerate(st):
                goal = np.array(locs[name][:2])
                radius = LAYOUT.switch_radius(st[i + 1]) if i + 1 < len(st) else LAYOUT.parking_radius_m
                d = np.linalg.norm(goal - here)
                assert d > radius + 0.05, (s.id, name)
                here = goal + (here - goal) / d * radius if i + 1 < len(st) else goal


# -- ground truth ---------------------------------------------------------------------------


def test_pattern_truth_cases():
    o = (0.55, 0.0)
    # no robot target, or the same target: harmony
    assert pattern_truth(0.55, 0.4, *o, math.nan, math.nan, 0.55, 0.2) == 0
    assert pattern_truth(0.55, 0.4, *o, 0.56, 0.38, 0.55, 0.2) == 0
    # same direction, different targets: harmony far from both, CP near the nearer one
    assert pattern_truth(0.55, 0.22, *o, 0.55, 0.4, 0.55, 0.05) == 0
    assert pattern_truth(0.55, 0.22, *o, 0.55, 0.4, 0.55, 0.15) == 2
    assert pattern_truth(0.55, 0.4, *o, 0.55, 0.22, 0.55, 0.30) == 2  # past the robot's target
    # oblique targets: CD, and CP once the human parks at its own
    assert pattern_truth(0.30, 0.25, *o, 0.55, 0.4, 0.45, 0.10) == 1
    assert pattern_truth(0.30, 0.25, *o, 0.55, 0.4, 0.31, 0.24) == 2


def test_truth_segments_from_a_series():
    t = np.arange(6) * DT
    segs = truth_segments(t, np.array([-1, 0, 0, 1, 1, 2]))
    assert [(s.label, s.start_ns, s.end_ns, s.annotator) for s in segs] == [
        ("WH", DT, 3 * DT, "ground-truth"),
        ("CD", 3 * DT, 5 * DT, "ground-truth"),
        ("CP", 5 * DT, 6 * DT, "ground-truth"),
    ]


def merged(segments, min_s=0.25):
    """The labels in order, short blips left out and equal neighbours merged."""
    out = []
    for s in segments:
        if (s.end_ns - s.start_ns) / 1e9 >= min_s and (not out or out[-1] != s.label):
            out.append(s.label)
    return out


@pytest.mark.parametrize("trial", range(1, 17))
def test_ground_truth_of_training_scenarios_matches_the_expected_patterns(trial):
    log = synthesize(participant=1 + trial % 4, trial=trial, seed=3)
    expected = list(LAYOUT.scenarios[f"Tr-S{trial}"].patterns)
    assert merged(log.segments) == expected
    assert log.metadata["scenario_description"]["expected_patterns"] == expected
    assert [e.data["reason"] for e in log.events if e.kind == "trial_end"] == ["done"]


# -- the world ------------------------------------------------------------------------------


def test_display_rules_switch_at_10_cm_and_30_cm_and_end_after_3_s_in_the_zone():
    # Ts-S4, sub-task 1: A (then the intermediate D_1: vanishes at 30 cm), D_1 (then D: 10 cm), D
    world = ComanipWorld(LAYOUT, LAYOUT.scenarios["Ts-S4"])
    locs = LAYOUT.locations["testing"]
    s = world.reset(ctx())
    assert [e.data["target"] for e in kinds(s, "target_shown")] == ["A"]
    s = drive(world, s, locs["A"], lambda s: len(kinds(s, "target_shown")) == 2)
    assert kinds(s, "target_shown")[-1].data["target"] == "D_1"
    assert kinds(s, "target_vanished")[-1].data["target"] == "A"
    assert 0.30 - 0.2 * DT * 1e-9 <= math.dist((s.x, s.y), locs["A"][:2]) < 0.30
    s = drive(world, s, locs["D_1"], lambda s: len(kinds(s, "target_shown")) == 3)
    assert kinds(s, "target_shown")[-1].data["target"] == "D"
    assert 0.10 - 0.2 * DT * 1e-9 <= math.dist((s.x, s.y), locs["D_1"][:2]) < 0.10
    # into D's parking zone, out again before 3 s (the clock restarts), then 3 s inside
    s = drive(world, s, locs["D"], lambda s: kinds(s, "parking_entered"))
    for _ in range(100):
        s = world.step(s, Command(), still(), DT)
    s = drive(world, s, (locs["D"][0] - 0.1, locs["D"][1]), lambda s: kinds(s, "parking_left"))
    s = drive(world, s, locs["D"], lambda s: len(kinds(s, "parking_entered")) == 2)
    entered = kinds(s, "parking_entered")[-1].t_ns
    s = drive(world, s, locs["D"], lambda s: kinds(s, "subtask_end"), limit=1000)
    assert kinds(s, "subtask_end")[0].t_ns - entered == 3_000_000_000
    assert kinds(s, "target_shown")[-1].data == {
        "target": "C",
        "subtask": 1,
        "x": locs["C"][0],
        "y": locs["C"][1],
        "radius_m": 0.05,
    }
    assert not world.done(s)


def test_a_training_trial_ends_3_s_after_parking_and_a_time_limit_ends_any_trial():
    world = ComanipWorld(LAYOUT, LAYOUT.scenarios["Tr-S13"])  # A, then E
    locs = LAYOUT.locations["training"]
    s = world.reset(ctx())
    s = drive(world, s, locs["A"], lambda s: len(kinds(s, "target_shown")) == 2)
    assert 0.098 <= math.dist((s.x, s.y), locs["A"][:2]) < 0.10  # within a step (1.6 mm)
    s = drive(world, s, locs["E"], lambda s: world.done(s))
    end = kinds(s, "trial_end")
    assert end[0].data == {"reason": "done"}
    assert end[0].t_ns - kinds(s, "parking_entered")[0].t_ns == 3_000_000_000
    s = world.reset(ctx())
    for _ in range(int(25.0 / (DT * 1e-9))):
        s = world.step(s, Command(), still(), DT)
    assert world.done(s) and kinds(s, "trial_end")[0].data == {"reason": "time_limit"}


def test_world_state_is_a_value_and_the_box_moves_with_the_twist():
    world = ComanipWorld(LAYOUT, LAYOUT.scenarios["Tr-S1"])
    s0 = world.reset(ctx())
    cmd = Command(twist=np.array([0.1, -0.2, 0, 0, 0, 0]), wrench=np.array([3.0, 4.0, 0, 0, 0, 0]))
    a = world.step(s0, cmd, HumanAction(1.0, 2.0, 5.0, 0.01, 0, 0.55, 0.0), DT)
    b = world.step(s0, cmd, HumanAction(1.0, 2.0, 5.0, 0.01, 0, 0.55, 0.0), DT)
    assert a == b and a is not s0 and s0.t_ns + DT == a.t_ns
    # the servo ramps the velocity from 0 to the command over the control period
    assert a.x == pytest.approx(s0.x + 0.05 * 0.008) and a.y == pytest.approx(s0.y - 0.1 * 0.008)
    assert (a.ax, a.ay) == pytest.approx((0.1 / 0.008, -0.2 / 0.008))
    branch = a._replace(x=0.7)  # a copy, the original untouched
    assert a.x != 0.7 and branch.x == 0.7
    obs = world.observe(a)
    h, r = obs.values["human/wrench"], obs.values["robot/wrench"]
    # forces as applied (plus offset and noise); torques about the centre from the lever arms
    assert h[:3] == pytest.approx([1.0, 2.0, 5.0], abs=0.6)
    assert h[5] == pytest.approx(0.15 * 2.0 + 0.01, abs=0.03)  # tz = r_x f_y + wrist
    assert h[4] == pytest.approx(0.05 * 1.0 - 0.15 * 5.0, abs=0.03)  # ty = r_z f_x - r_x f_z
    # the wrist sensor: the box on the robot, F_H - m a; not the commanded active force (3, 4)
    m = LAYOUT.box_mass_kg
    assert r[:3] == pytest.approx([1.0 - m * a.ax, 2.0 - m * a.ay, 5.0], abs=0.6)
    assert r[3:] == pytest.approx(h[3:], abs=0.05)  # the box does not rotate: the human's torque
    assert obs.values["object/twist"][:2] == pytest.approx([0.1, -0.2])
    assert obs.values["task/target"][3] == world.names.index("A")
    assert obs.values["truth/pattern"][0] == 0  # WH: the robot has no target of its own
    assert set(obs.values) == set(world.columns)


# -- the human model ------------------------------------------------------------------------


def test_participants_differ_and_are_seeded():
    ps = [participant_params(p, seed=0, cohort="testing") for p in range(1, 21)]
    assert participant_params(4, 0, "testing") == ps[3] and participant_params(4, 1, "testing") != ps[3]
    delays = np.array([p.delay_s for p in ps])
    assert 0.13 < delays.mean() < 0.19 and delays.std() > 0.01
    assert len({p.stiffness for p in ps}) == 20
    assert all(30 <= p.force_max_n <= 50 for p in ps)


def test_the_human_reacts_after_its_delay_and_pushes_toward_its_target():
    world, human, scenario = closed_loop_setup({"scenario_id": "Tr-S1", "participant": 2, "seed": 0})
    c = ctx(1)
    s = world.reset(c)
    human.reset(c)
    targets, pushes = [], []
    for _ in range(750):
        act = human.act(s.t_ns, world.observe(s))
        targets.append(act.target)
        pushes.append((act.fx, act.fy))
        s = world.step(s, Command(), act, DT)  # the box does not move: the human pushes harder
    adopted = targets.index(world.names.index("A")) * DT * 1e-9
    assert set(targets) == {-1, world.names.index("A")}
    assert human.params.delay_s <= adopted < human.params.delay_s + DT * 1e-9
    fx, fy = np.mean(pushes[700:750], axis=0)  # 5.6-6 s: the re-plans ask for ever more force
    early = np.mean(pushes[200:250], axis=0)[1]  # 1.6-2 s
    assert fy > 5 and fy > 5 * abs(fx) and fy > 2 * early  # toward A, which lies along +y
    assert np.abs(pushes[: int(adopted / (DT * 1e-9))]).max() < 4  # before: tremor only


# -- synthesised logs -----------------------------------------------------------------------


def test_synthesize_is_deterministic_and_seeded():
    a, b = synthesize(3, 7, seed=1), synthesize(3, 7, seed=1)
    assert a == b
    assert synthesize(3, 7, seed=2) != a


def test_a_synthesised_log_has_the_streams_metadata_and_rates():
    log = synthesize(3, 7, seed=1)
    m = log.metadata
    assert m["log_id"] == "comanip-p03-train-t07"
    assert (m["scenario"], m["participant"], m["trial"], m["condition"], m["scenario_id"], m["seed"]) == (
        "comanipulation",
        3,
        7,
        "training",
        "Tr-S7",
        1,
    )
    desc = m["scenario_description"]
    assert desc["robot_target"] == "C" and desc["workspace"]["x_m"] == [0.30, 0.80]
    assert set(desc["objects"]) == set(LAYOUT.locations["training"])
    assert log["human/wrench"].rate_hz() == pytest.approx(1000.0)
    assert log["robot/wrench"].rate_hz() == pytest.approx(1000.0)
    assert log["object/pose"].rate_hz() == pytest.approx(125.0)
    assert log["human/wrench"].frame == "world" and log["human/wrench"].units[3] == "N·m"
    assert {"object/twist", "robot/cmd_twist", "robot/target", "task/target", "truth/pattern"} <= set(
        log.streams
    )
    assert {s.label for s in log.segments} <= set(PATTERNS)
    # the robot (unyielding, toward C) holds C as its target once the human pushes
    tg = log["robot/target"].values
    assert np.allclose(tg[np.isfinite(tg[:, 0])][:, :2], LAYOUT.locations["training"]["C"][:2])
    # the 125 Hz truth and the segments agree
    truth = log["truth/pattern"].values[:, 0]
    assert truth_segments(log["truth/pattern"].t_ns, truth) == list(log.segments)


def test_testing_condition_and_parameters():
    assert parse_condition("") == ("training", "comanip-unyielding", {})
    assert parse_condition("test:comanip-ml:model=m.skops,vote=5") == (
        "testing",
        "comanip-ml",
        {"model": "m.skops", "vote": 5},
    )
    assert parse_condition("comanip-passive")[:2] == ("testing", "comanip-passive")
    log = synthesize(2, 9, seed=0, condition="test:comanip-passive")
    assert log.metadata["log_id"] == "comanip-p02-test-passive-t09"
    assert log.metadata["scenario_id"] == "Ts-S4" and log.metadata["condition"] == "test:comanip-passive"
    assert len([e for e in log.events if e.kind == "subtask_end"]) == 4
    assert np.isnan(log["robot/target"].values[:, 0]).all()  # a passive robot has no target


def test_synthesised_logs_survive_an_mcap_round_trip(tmp_path):
    from replay.readers import open_log
    from replay.readers.writers import write_mcap

    log = synthesize(1, 5, seed=0)
    write_mcap(log, tmp_path / "t.mcap")
    back = open_log(tmp_path / "t.mcap")
    assert isinstance(back, Log) and back == log


def test_the_scenario_is_registered():
    scen = scenarios()["comanipulation"]
    assert scen.rate_hz == 125.0 and scen.closed_loop is closed_loop_setup
    logs = list(synthesize_logs("comanipulation", participants=1, trials=2, seed=0))
    assert [lg.metadata["scenario_id"] for lg in logs] == ["Tr-S1", "Tr-S2"]


# -- closed loop ----------------------------------------------------------------------------


def closed(sid: str, pipeline: str, participant: int = 2, seed: int = 0, robot_target: str = ""):
    meta = {"scenario": "comanipulation", "scenario_id": sid, "participant": participant, "seed": 0}
    world, human, scenario = closed_loop_setup(meta, seed)
    if robot_target:  # the robot is sent elsewhere
        scenario = {**scenario, "robot_target": robot_target}
        scenario["robot_target_xyz"] = scenario["objects"][robot_target]
    run = run_closed_loop(
        world, human, make_pipeline(pipeline), scenario, rate_hz=125.0, seed=seed, max_s=30, metadata=meta
    )
    w = run.world
    assert [e.data["reason"] for e in w.events if e.kind == "trial_end"] == ["done"]
    duration = (w.end_ns - w.start_ns) / 1e9
    force = float(np.hypot(*w["human/wrench"].values[:, :2].T).mean())
    return run, duration, force


@pytest.mark.parametrize("participant", [1, 5])
def test_an_unyielding_robot_toward_a_wrong_target_costs_time_and_force(participant):
    # Tr-S1: the human is shown A; the unyielding robot pulls toward C (the other way) or A
    _, t_wrong, f_wrong = closed("Tr-S1", "comanip-unyielding", participant, robot_target="C")
    _, t_passive, f_passive = closed("Tr-S1", "comanip-passive", participant)
    _, t_right, f_right = closed("Tr-S1", "comanip-unyielding", participant)
    # resistance makes the person slower and costs force; help toward the person's own target
    # makes it faster (the re-plan from the box's state accepts it); in a first trial (no
    # adaptation yet) the person still pays the damping of the faster box itself, so the force
    # is about the passive one (participant 1: 2 % less; participant 5: 21 % more)
    assert t_wrong > t_passive + 1.0 and t_passive > t_right + 1.0
    assert f_wrong > 1.5 * f_passive and f_right < 1.3 * f_passive
    # an oblique wrong target (Tr-S9: human E, robot A, 45 degrees apart) still costs force
    _, _, f_oblique = closed("Tr-S9", "comanip-unyielding", participant)
    _, _, f_oblique_passive = closed("Tr-S9", "comanip-passive", participant)
    assert f_oblique > 1.25 * f_oblique_passive


def test_closed_loop_setup_resimulates_a_logs_trial():
    log = synthesize(4, 21, seed=2)  # Tr-S5
    world, human, scenario = closed_loop_setup(dict(log.metadata), seed=9)
    assert world.scenario.id == "Tr-S5" and scenario == log.metadata["scenario_description"]
    assert human.params == participant_params(4, 2)  # the log's person, from its synthesis seed
    run, *_ = closed("Tr-S5", "comanip-unyielding", participant=4)
    truth = run.world["truth/pattern"]
    assert merged(truth_segments(truth.t_ns, truth.values[:, 0])) == ["WH", "CP"]
    assert run.world.metadata["mode"] == "closed"


def test_a_plan_log_re_simulates_like_the_full_testing_log():
    from replay.engine import run_closed_loop
    from replay.pipelines import make_pipeline
    from replay.studies.comanipulation.scenario import closed_loop_setup, synthesize

    plan, full = (
        synthesize(2, 3, seed=1, condition="plan"),
        synthesize(2, 3, seed=1, condition="test:comanip-passive"),
    )
    assert (
        list(plan.streams) == ["object/pose"] and plan.metadata["scenario_id"] == full.metadata["scenario_id"]
    )
    runs = []
    for log in (plan, full):
        world, human, task = closed_loop_setup(dict(log.metadata), 0)
        runs.append(
            run_closed_loop(world, human, make_pipeline("comanip-passive"), task, 125.0, seed=4, max_s=91)
        )
    assert runs[0].outputs == runs[1].outputs and runs[0].world.streams == runs[1].world.streams
