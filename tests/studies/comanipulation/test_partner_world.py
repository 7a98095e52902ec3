"""Issue #17, the co-manipulation partner and world: a person who re-plans, adapts across
trials and has partner knobs; a wrist sensor that measures the box; the protocol's cohorts and
per-trial seeds."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from replay.engine import run_closed_loop
from replay.pipelines import make_pipeline
from replay.pipelines.base import Context
from replay.scenarios import scenarios
from replay.studies.comanipulation.human import (
    PARTNER_KNOBS,
    adaptation_state,
    check_partner,
    participant_params,
)
from replay.studies.comanipulation.layout import load_layout
from replay.studies.comanipulation.scenario import CONTROL_DT_NS, closed_loop_setup, synthesize

LAYOUT = load_layout()


def closed(meta: dict, pipeline: str, seed: int = 0, robot_target: str = ""):
    world, human, task = closed_loop_setup(meta, seed)
    if robot_target:
        task = {**task, "robot_target": robot_target, "robot_target_xyz": task["objects"][robot_target]}
    run = run_closed_loop(
        world, human, make_pipeline(pipeline), task, rate_hz=125.0, seed=seed, max_s=91, metadata=meta
    )
    w = run.world
    return run, float(np.hypot(*w["human/wrench"].values[:, :2].T).mean())


# -- the protocol -----------------------------------------------------------------------------


def test_training_and_test_participants_are_different_people():
    train = [participant_params(p, 0, "training") for p in range(1, 9)]
    test = [participant_params(p, 0, "testing") for p in range(1, 21)]
    assert not {t.stiffness for t in train} & {t.stiffness for t in test}
    log_train = synthesize(3, 1, seed=0)
    log_test = synthesize(3, 1, seed=0, condition="test:comanip-passive")
    assert log_train.metadata["human_model"] != log_test.metadata["human_model"]
    # a test log's closed-loop re-simulation gets the test person back
    _, human, _ = closed_loop_setup(dict(log_test.metadata), 0)
    assert human.params == participant_params(3, 0, "testing")


def test_every_trial_has_its_own_noise_even_under_one_run_seed():
    # Ts trials 1 and 6 are both Ts-S1: same scenario, same person, same run seed
    a, b = (synthesize(2, t, seed=0, condition="plan") for t in (1, 6))
    assert a.metadata["scenario_id"] == b.metadata["scenario_id"] == "Ts-S1"
    ra, _ = closed(dict(a.metadata), "comanip-passive", seed=5)
    rb, _ = closed(dict(b.metadata), "comanip-passive", seed=5)
    ha, hb = ra.world["human/wrench"].values, rb.world["human/wrench"].values
    n = min(len(ha), len(hb))
    assert not np.array_equal(ha[:n], hb[:n])
    # and the same trial twice is the same bytes
    rc, _ = closed(dict(a.metadata), "comanip-passive", seed=5)
    assert rc.world.streams == ra.world.streams
    full_a, full_b = (synthesize(2, t, seed=0, condition="test:comanip-passive") for t in (1, 6))
    assert not np.array_equal(full_a["robot/wrench"].values[:500], full_b["robot/wrench"].values[:500])


# -- sensing ------------------------------------------------------------------------------------


def test_the_wrist_sensor_measures_the_human_push_less_the_box_inertia():
    log = synthesize(2, 9, seed=0)  # Tr-S9: the unyielding robot pushes elsewhere, 6 N
    h, r = log["human/wrench"], log["robot/wrench"]
    tw = log["object/twist"]
    ticks = np.searchsorted(h.t_ns, tw.t_ns)  # the 1 kHz samples at the control ticks
    acc = np.diff(tw.values[:, :2], axis=0) / (CONTROL_DT_NS * 1e-9)  # over each period
    meas = r.values[ticks[1:], :2] - h.values[ticks[1:], :2]
    resid = meas + LAYOUT.box_mass_kg * acc
    assert np.abs(resid).mean() < 0.4  # offsets and noise only (0.1 N each, two sensors)
    assert np.abs(LAYOUT.box_mass_kg * acc).max() > 1.0  # the inertia is there to see
    # the robot's own active force (6 N toward A) is not what the sensor reads: it is logged
    # beside it as the controller's value
    active = log["robot/active_wrench"]
    assert active.rate_hz() == pytest.approx(125.0)
    assert np.hypot(*active.values[:, :2].T).max() == pytest.approx(6.0, abs=0.01)
    assert np.abs(r.values[:, :2] - h.values[:, :2]).mean() < 1.0


# -- the partner knobs --------------------------------------------------------------------------


def test_partner_knobs_are_checked_and_kept_in_the_log():
    with pytest.raises(ValueError, match="'speed'.*adaptation, reaction, stiffness"):
        check_partner({"speed": 2.0})
    with pytest.raises(ValueError, match="positive"):
        check_partner({"stiffness": 0.0})
    assert scenarios()["comanipulation"].partner == PARTNER_KNOBS
    assert "partner" not in synthesize(1, 2, seed=0).metadata
    assert "partner" not in synthesize(1, 2, seed=0, partner={}).metadata
    log = synthesize(1, 2, seed=0, condition="plan", partner={"stiffness": 1.5, "adaptation": 0.5})
    assert log.metadata["partner"] == {"stiffness": 1.5, "adaptation": 0.5}
    _, human, _ = closed_loop_setup(dict(log.metadata), 0)
    base = participant_params(1, 0, "testing")
    assert human.params.stiffness == pytest.approx(1.5 * base.stiffness)
    assert human.params.learn_rate == 0.5 and human.params.delay_s == base.delay_s
    assert human.compensation == pytest.approx(adaptation_state(4, 0.5))


def test_the_stiffness_knob_changes_the_synthesised_trial():
    a = synthesize(1, 3, seed=0, condition="test:comanip-passive")
    b = synthesize(1, 3, seed=0, condition="test:comanip-passive", partner={"stiffness": 2.0})
    assert a.metadata["human_model"]["stiffness"] * 2 == pytest.approx(b.metadata["human_model"]["stiffness"])
    assert not np.array_equal(a["human/wrench"].values[:2000], b["human/wrench"].values[:2000])


# -- the person -----------------------------------------------------------------------------------


def test_adaptation_grows_across_trials_and_is_fixed_within_one():
    c = [adaptation_state(4 * (k - 1)) for k in range(1, 11)]
    assert c[0] == 0.0 and all(b > a for a, b in zip(c, c[1:], strict=False)) and c[-1] < 1.0
    assert adaptation_state(36, 1.5) > adaptation_state(36) > adaptation_state(36, 0.5)
    meta = {"scenario": "comanipulation", "scenario_id": "Ts-S2", "participant": 1, "seed": 0}
    comp = [closed_loop_setup({**meta, "trial": k}, 0)[1].compensation for k in (2, 7)]
    assert comp == pytest.approx([adaptation_state(4), adaptation_state(24)])


def test_an_adapted_person_needs_less_force_against_a_resisting_robot():
    meta = {"scenario": "comanipulation", "scenario_id": "Tr-S1", "participant": 1, "seed": 0}
    _, first = closed({**meta, "trial": 1}, "comanip-unyielding", robot_target="C")
    _, late = closed({**meta, "trial": 32}, "comanip-unyielding", robot_target="C")
    _, slow = closed(
        {**meta, "trial": 32, "partner": {"adaptation": 0.05}}, "comanip-unyielding", robot_target="C"
    )
    assert late < 0.95 * first and slow > late


def _perturbed_force_change(moving: bool) -> float:
    """The change of the handle force one 1 ms step after the box is displaced by 1 cm (before
    the person can see it), at rest on the target or while moving toward it."""
    world, human, _ = closed_loop_setup({"scenario_id": "Tr-S1", "participant": 2, "seed": 0})
    human.reset(Context({}, {}, np.random.default_rng(0), CONTROL_DT_NS))
    ax, ay = human.xy[human.names.index("A")]
    t, dt = 0, 1_000_000
    x, y = (0.55, 0.0) if moving else (ax, ay)
    human.respond(t, x, y, 0.0, 0.0, human.names.index("A"))
    for _ in range(400):  # adopt the target, and (at rest) let the movement's time run out
        t += dt
        human.respond(t, x, y, 0.0, 0.0, human.names.index("A"))
    if not moving:
        human.t_left, human.corrected = 0.0, True
    assert (human.t_left > 0.0) == moving
    a, b = copy.deepcopy(human), copy.deepcopy(human)
    fa = a.respond(t + dt, x, y, 0.0, 0.0, human.names.index("A")).fx
    fb = b.respond(t + dt, x + 0.01, y, 0.0, 0.0, human.names.index("A")).fx
    return fa - fb


def test_the_arm_is_less_stiff_during_a_movement_than_at_rest():
    p = participant_params(2, 0, "training")
    rest, move = _perturbed_force_change(False), _perturbed_force_change(True)
    assert rest > 0 and move > 0
    assert move / rest == pytest.approx(p.move_fraction, rel=0.02)  # Gomi & Kawato 1997


def test_a_primary_movement_that_ends_off_target_is_followed_by_a_corrective_one():
    import dataclasses

    meta = {"scenario": "comanipulation", "scenario_id": "Tr-S1", "participant": 3, "seed": 0, "trial": 1}
    corrected = 0
    for seed in range(1, 7):
        world, human, task = closed_loop_setup(meta, seed)
        human.params = dataclasses.replace(human.params, aim_error=0.2)  # 8 cm std over 40 cm
        aims: list[tuple[float, float, float, float]] = []
        plan = human._movement

        def record(gx: float, gy: float, x: float, y: float, plan=plan, aims=aims) -> None:
            aims.append((gx, gy, x, y))
            plan(gx, gy, x, y)

        human._movement = record
        run = run_closed_loop(
            world, human, make_pipeline("comanip-passive"), task, 125.0, seed=seed, max_s=30, metadata=meta
        )
        assert [e.data["reason"] for e in run.world.events if e.kind == "trial_end"] == ["done"]
        tx, ty = human.xy[human.names.index("A")]
        if np.hypot(aims[0][0] - tx, aims[0][1] - ty) <= 0.05:
            continue  # the primary aimed inside the zone
        corrected += 1
        assert len(aims) >= 2  # the primary, then a correction, which aims at the target itself
        assert (aims[-1][0], aims[-1][1]) == (tx, ty)
        # it starts where the primary left the box: near the primary's aim (or the workspace edge
        # before it), far from the start
        to_aim = np.hypot(aims[1][2] - aims[0][0], aims[1][3] - aims[0][1])
        assert to_aim < 0.25 * np.hypot(aims[1][2] - aims[0][2], aims[1][3] - aims[0][3])
    assert corrected >= 2
