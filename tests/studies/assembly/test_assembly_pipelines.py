"""Assembly pipelines (issue #7): MaxEnt inference, precedence constraints, costs, hindsight choice."""

from __future__ import annotations

import math

import numpy as np
import pytest

from replay.pipelines import make_pipeline
from replay.pipelines.assembly import (
    ROTATION,
    TRANSLATION,
    HindsightController,
    MaxEntIntent,
    Precedence,
    cap_probs,
    expected_costs,
    goal_values,
    huber_cost,
    maxent_batch,
    robot_stops,
    shortest_order,
    value_to_go,
)
from replay.pipelines.base import Context, Intent, Observation

GOALS = {"A": [-0.2, 0.0, 0.0], "B": [0.0, 0.0, 0.0], "C": [0.2, 0.0, 0.0]}


def _ctx(scenario: dict) -> Context:
    return Context(scenario, {}, np.random.default_rng(0), int(1e8))


def _obs(t_ns: int, **values) -> Observation:
    v = {k.replace("__", "/"): np.asarray(x, dtype=float) for k, x in values.items()}
    return Observation(t_ns, v, {k: t_ns for k in v})


def _straight_to_b(n: int = 30) -> np.ndarray:
    start, end = np.array([0.05, -0.4, 0.1]), np.array(GOALS["B"])
    return start + np.linspace(0, 1, n)[:, None] * (end - start)


def _run_intent(model: MaxEntIntent, path: np.ndarray) -> np.ndarray:
    model.reset(_ctx({"objects": GOALS}))
    out = []
    for i, p in enumerate(path):
        out.append(model.update(i * int(1e8), _obs(i * int(1e8), hand__pose=[*p, 0, 0, 0, 1])).probs)
    return np.array(out)


def test_maxent_puts_the_goal_headed_for_first_and_the_cap_holds():
    probs = _run_intent(MaxEntIntent(beta=20.0, cap=0.99), _straight_to_b())
    assert np.allclose(probs.sum(axis=1), 1.0)
    assert probs[-1, 1] > probs[-1, 0] and probs[-1, 1] > probs[-1, 2]
    assert probs[-1, 1] > 0.9
    sharp = _run_intent(MaxEntIntent(beta=80.0, cap=0.99), _straight_to_b())
    assert sharp[-1, 1] == pytest.approx(0.99)  # uncapped it would be ~1 - 1e-7: at the cap, not above
    assert sharp.max() <= 0.99 + 1e-12
    assert (sharp > 0).all()  # no goal becomes impossible
    uncapped = _run_intent(MaxEntIntent(beta=80.0, cap=1.0), _straight_to_b())
    assert uncapped[-1, 1] > 0.999


def test_maxent_incremental_equals_the_batch_formula():
    path = _straight_to_b(12)
    for beta in (1.0, 8.0):
        probs = _run_intent(MaxEntIntent(beta=beta, cap=1.0), path)
        for k in range(len(path)):
            expect = maxent_batch(path[0], path[k], np.array(list(GOALS.values())), beta, np.full(3, 1 / 3))
            np.testing.assert_allclose(probs[k], expect, rtol=1e-10)


def test_cap_shares_the_excess_in_proportion():
    p = cap_probs(np.array([0.995, 0.004, 0.001]), 0.99)
    np.testing.assert_allclose(p, [0.99, 0.008, 0.002])
    np.testing.assert_array_equal(cap_probs(np.array([0.5, 0.5]), 0.99), [0.5, 0.5])


def _feed(prec: Precedence, t: float, probs: np.ndarray, ticks: int, done=None):
    """``ticks`` updates 0.1 s apart from ``t``; returns (t after, the last update's result)."""
    done = np.zeros(len(probs)) if done is None else done
    out = None
    for _ in range(ticks):
        out = prec.update(t, probs, done)
        t = round(t + 0.1, 9)
    return t, out


HIGH, LOW, GONE = np.array([0.95, 0.03, 0.02]), np.array([0.85, 0.1, 0.05]), np.array([0.02, 0.95, 0.03])


def test_precedence_frees_a_robot_constraint_when_the_timer_stops_having_reached_the_minimum_time():
    prec = Precedence(np.array([1, 3, 2]), np.array([2.0, 1.0, 1.0]), threshold=0.9)
    t, (possible, working) = _feed(prec, 0.0, HIGH, 30)  # 2.9 s recorded, the person still there
    assert working == 0 and not possible[0] and prec.state[0] == 1  # not while the timer runs
    assert prec.timers(t - 0.1)[0] == pytest.approx(2.9)
    t, (possible, working) = _feed(prec, t, GONE, 4)  # left, but for less than the dwell (0.5 s)
    assert working == 0 and prec.state[0] == 1
    t, (possible, working) = _feed(prec, t, GONE, 1)  # 0.5 s gone: the timer stops, the piece frees
    assert prec.state[0] == 3 and possible[0] and working == 1  # (the timer of piece 1 runs now)
    # a free piece stays free; a photographed piece is no longer possible
    possible, _ = prec.update(t, LOW, np.array([1.0, 0, 0]))
    assert list(possible) == [False, True, True]


def test_precedence_too_short_a_visit_keeps_the_constraint_and_visits_accumulate():
    prec = Precedence(np.array([1, 3, 2]), np.array([2.0, 1.0, 1.0]))
    t, _ = _feed(prec, 0.0, HIGH, 13)  # 1.2 s recorded
    t, _ = _feed(prec, t, GONE, 10)  # left: the timer stops short of 2 s
    assert prec.state[0] == 1 and prec.timers(t)[0] == pytest.approx(1.2)
    t, _ = _feed(prec, t, HIGH, 10)  # back for 0.9 s more: 2.1 s in all
    assert prec.state[0] == 1
    t, _ = _feed(prec, t, GONE, 10)
    assert prec.state[0] == 3 and prec.timers(t)[0] == pytest.approx(2.1)


def test_a_dip_below_the_threshold_neither_stops_nor_restarts_the_timer():
    """2 cm tracking noise makes the belief of the piece the hand rests on dip for a tick or two:
    the study's timer (hysteresis: release at 0.5, dwell 0.5 s) rides through; issue #7's reading
    (restart on any dip) never reaches the minimum time."""
    dips = [HIGH] * 8 + [LOW] + [HIGH] * 7 + [np.array([0.4, 0.5, 0.1])] * 2 + [HIGH] * 8 + [GONE] * 6
    study = Precedence(np.array([1, 3, 2]), np.array([2.0, 1.0, 1.0]))
    old = Precedence(np.array([1, 3, 2]), np.array([2.0, 1.0, 1.0]), 0.9, 0.0, 0.9, False, False)
    for k, p in enumerate(dips):
        study.update(k * 0.1, p, np.zeros(3))
        old.update(k * 0.1, p, np.zeros(3))
    assert study.state[0] == 3 and study.timers(3.1)[0] == pytest.approx(2.5)
    assert old.state[0] == 1  # runs of 0.7, 0.6 and 0.7 s: never 2 s
    # issue #7's reading frees during the work, as soon as one run reaches the minimum
    old2 = Precedence(np.array([1, 3, 2]), np.array([2.0, 1.0, 1.0]), 0.9, 0.0, 0.9, False, False)
    _feed(old2, 0.0, HIGH, 21)
    assert old2.state[0] == 3


def test_the_hindsight_timer_option_is_checked():
    assert make_pipeline("assembly-hindsight", timer="issue-7").params["timer"] == "issue-7"
    with pytest.raises(ValueError, match="issue-7"):
        make_pipeline("assembly-hindsight", timer="restart")


def test_the_robot_slows_near_the_hand_with_either_algorithm():
    from replay.pipelines.assembly import SLOW_FAR, SLOW_NEAR, FixedSequenceController, speed_scale

    ee = np.array([0.0, 0.0, 0.3, 1.0, 0.0, 0.0, 0.0])
    assert speed_scale(None, ee, SLOW_NEAR, SLOW_FAR) == 1.0
    assert speed_scale(np.array([0.0, 0.0, 0.3 - SLOW_NEAR / 2]), ee, SLOW_NEAR, SLOW_FAR) == 0.0
    mid = (SLOW_NEAR + SLOW_FAR) / 2
    assert speed_scale(np.array([0.0, 0.0, 0.3 - mid]), ee, SLOW_NEAR, SLOW_FAR) == pytest.approx(0.5)
    assert speed_scale(np.array([0.0, 0.0, 0.3 - SLOW_FAR - 0.1]), ee, SLOW_NEAR, SLOW_FAR) == 1.0
    task = _task()
    far_ee = np.array([0.2, 0.4, 0.4, 1.0, 0.0, 0.0, 0.0])  # 0.4 m or more from every goal
    for ctl in (HindsightController(), FixedSequenceController()):
        ctl.reset(_ctx(task))
        speeds = []
        for hand in ([0.0, -0.6, 0.0], [0.2, 0.4 - mid, 0.4]):  # far away; halfway in the band
            obs = _obs(0, robot__ee_pose=far_ee, task__robot_done=[0, 0, 0], hand__pose=[*hand, 0, 0, 0, 1])
            speeds.append(float(np.linalg.norm(ctl.command(0, obs, Intent(tuple(GOALS))).twist[:3])))
        assert speeds[0] == pytest.approx(0.15) and speeds[1] == pytest.approx(0.075)


def test_the_fixed_order_does_not_start_on_a_robot_constrained_piece():
    pts = np.array([[0.3, 0, 0], [-0.3, 0, 0], [0.1, 0, 0], [-0.1, 0, 0]])
    assert shortest_order(np.array([0.4, 0, 0]), pts) == (0, 2, 3, 1)  # would start on 0
    order = shortest_order(np.array([0.4, 0, 0]), pts, np.array([True, False, False, False]))
    assert order[0] != 0 and order == (2, 0, 3, 1)
    from replay.pipelines.assembly import FixedSequenceController
    from replay.studies.assembly.scenario import description

    d = description()
    ctl = FixedSequenceController()
    ctl.reset(_ctx(d))
    ee = np.array([*d["robot_home"], 1.0, 0.0, 0.0, 0.0])
    cmd = ctl.command(
        0, _obs(0, robot__ee_pose=ee, task__robot_done=[0] * 4, task__human_done=[0] * 4), Intent(())
    )
    assert cmd.mode == "photo" and d["constraints"][cmd.target_id] != 1  # moving from t = 0


def test_beta_puts_every_piece_the_hand_works_on_above_the_threshold():
    """The station's row is 12 cm apart: at beta 60 /m the noise-free belief of the piece the
    hand rests on passes 0.9 on every piece; at 40 /m the middle pieces never do."""
    from replay.studies.assembly.human import HAND_OFFSET, HAND_REST
    from replay.studies.assembly.scenario import description

    d = description()

    def final(beta, piece):
        m = MaxEntIntent(beta)
        m.reset(_ctx(d))
        start, goal = np.array(HAND_REST), np.array(d["objects"][piece]) + HAND_OFFSET
        for k in range(40):
            s = min(1.0, k / 12)
            p = start + (goal - start) * (10 * s**3 - 15 * s**4 + 6 * s**5)
            probs = m.update(k, _obs(k, hand__pose=[*p, 0, 0, 0, 1])).probs
        return probs[list(d["objects"]).index(piece)]

    assert all(final(60.0, g) > 0.9 for g in d["objects"])
    assert final(40.0, "WP2") < 0.9 and final(40.0, "WP3") < 0.9


def test_robot_stop_rule():
    assert robot_stops(np.array([False, False, False]), -1)
    assert robot_stops(np.array([False, True, False]), 1)  # only where the human works
    assert not robot_stops(np.array([False, True, False]), -1)
    assert not robot_stops(np.array([False, True, False]), 0)
    assert not robot_stops(np.array([True, True, False]), 1)


def test_huber_cost_and_value_to_go():
    L, delta, c = TRANSLATION
    assert huber_cost(0.035, L, delta, c) == pytest.approx(c + L / delta * 0.035)
    assert huber_cost(0.5, L, delta, c) == pytest.approx(L + c)
    assert value_to_go(0.035, L, delta, c) == pytest.approx(L / (2 * delta) * 0.035**2 + c * 0.035)
    assert value_to_go(0.5, L, delta, c) == pytest.approx((L + c) * 0.5 - L * delta / 2)
    for args in (TRANSLATION, ROTATION):
        d = args[1]
        assert value_to_go(d, *args) == pytest.approx(value_to_go(d + 1e-12, *args))
        assert huber_cost(d, *args) == pytest.approx(huber_cost(d + 1e-12, *args))
        # the value-to-go is the integral of the cost: its slope is the cost per unit time
        for x in (0.3 * d, 3 * d):
            slope = (value_to_go(x + 1e-7, *args) - value_to_go(x - 1e-7, *args)) / 2e-7
            assert slope == pytest.approx(float(huber_cost(x, *args)), rel=1e-5)
    assert value_to_go(0.0, L, delta, c) == 0.0


def _task(constraints=(3, 3, 3)):
    q = [1.0, 0.0, 0.0, 0.0]
    return {
        "objects": GOALS,
        "goal_poses": {k: [v[0], v[1], v[2] + 0.15, *q] for k, v in GOALS.items()},
        "constraints": dict(zip(GOALS, constraints, strict=True)),
        "min_times": dict.fromkeys(GOALS, 2.0),
        "robot_home": [0.0, 0.4, 0.4],
    }


def test_hindsight_picks_the_goal_of_least_expected_cost():
    task = _task()
    ctl = HindsightController(conflict=5.0)
    ctl.reset(_ctx(task))
    ee = np.array([-0.15, 0.05, 0.2, 1.0, 0.0, 0.0, 0.0])  # nearest to A's goal pose
    probs = np.array([0.6, 0.3, 0.1])  # ...but the human most likely goes to A
    goals = np.array([task["goal_poses"][k] for k in GOALS])
    values = goal_values(ee, goals)
    by_hand = [values[r] + 5.0 * probs[r] for r in range(3)]
    np.testing.assert_allclose(expected_costs(values, probs, 5.0), by_hand)
    obs = _obs(0, robot__ee_pose=ee, task__robot_done=[0, 0, 0])
    cmd = ctl.command(0, obs, Intent(tuple(GOALS), probs))
    assert cmd.target_id == "ABC"[int(np.argmin(by_hand))]
    assert cmd.target_id != "A"  # the conflict term steers it away from the human's goal
    # the twist heads for the chosen goal
    goal = goals["ABC".index(cmd.target_id)]
    assert np.dot(cmd.twist[:3], goal[:3] - ee[:3]) > 0
    # with a belief spread evenly, the nearest goal wins
    cmd = ctl.command(0, obs, Intent(tuple(GOALS), np.full(3, 1 / 3)))
    assert cmd.target_id == "A"


def test_hindsight_stops_and_ignores_constrained_goals():
    ctl = HindsightController()
    ctl.reset(_ctx(_task((1, 1, 3))))
    ee = np.array([0.0, 0.3, 0.3, 1.0, 0.0, 0.0, 0.0])
    probs = np.array([0.004, 0.006, 0.99])
    obs = _obs(0, robot__ee_pose=ee, task__robot_done=[0, 0, 0])
    cmd = ctl.command(0, obs, Intent(tuple(GOALS), probs))
    # A and B under robot constraints; C is the only possible one and the human works there
    assert cmd.mode == "idle" and cmd.target_id == "" and not np.any(cmd.twist)
    assert list(cmd.debug["possible"]) == [0.0, 0.0, 1.0]


def test_shortest_order():
    pts = np.array([[0.3, 0, 0], [-0.3, 0, 0], [0.1, 0, 0], [-0.1, 0, 0]])
    assert shortest_order(np.array([-0.4, 0, 0]), pts) == (1, 3, 2, 0)
    assert shortest_order(np.array([0.4, 0, 0]), pts) == (0, 2, 3, 1)


def test_pipelines_are_registered_with_parameters():
    p = make_pipeline("assembly-hindsight", beta=10.0)
    assert p.params["beta"] == 10.0 and "hand/pose" in p.inputs
    assert make_pipeline("assembly-fixed-sequence").name == "assembly-fixed-sequence"
    assert math.isclose(ROTATION[1], math.pi / 32)


def test_the_intent_model_equals_the_reference_update_with_the_cap():
    from replay.pipelines.assembly import maxent_step

    path = _straight_to_b(25)
    probs = _run_intent(MaxEntIntent(beta=40.0, cap=0.99), path)
    goals = np.array(list(GOALS.values()))
    logp = np.full(3, -np.log(3))
    for k in range(1, len(path)):
        logp = maxent_step(logp, path[k - 1], path[k], goals, 40.0, 0.99)
        np.testing.assert_allclose(probs[k], np.exp(logp), rtol=1e-9, atol=1e-15)
    assert probs[-1].max() == pytest.approx(0.99)


def test_goal_values_equal_the_vector_formula():
    goals = np.array([[0.1, 0.0, 0.2, 1.0, 0.0, 0.0, 0.0], [0.3, 0.1, 0.1, 0.0, 0.0, 0.0, 1.0]])
    ee = np.array([0.12, 0.01, 0.2, 0.9950042, 0.0, 0.0998334, 0.0])
    dt = np.linalg.norm(goals[:, :3] - ee[:3], axis=1)
    dr = 2 * np.arccos(np.minimum(1, np.abs(goals[:, 3:] @ ee[3:])))
    expect = value_to_go(dt, *TRANSLATION) + 0.07 * value_to_go(dr, *ROTATION)
    np.testing.assert_allclose(goal_values(ee, goals), expect, rtol=1e-12)
