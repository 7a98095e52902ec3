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


def test_precedence_frees_a_robot_constraint_only_after_the_minimum_time_above_threshold():
    prec = Precedence(np.array([1, 3, 2]), np.array([2.0, 1.0, 1.0]), threshold=0.9)
    done = np.zeros(3)
    high, low = np.array([0.95, 0.03, 0.02]), np.array([0.85, 0.1, 0.05])
    t = 0.0
    for _ in range(19):  # 1.8 s above
        possible, working = prec.update(t, high, done)
        t += 0.1
    assert working == 0 and not possible[0] and prec.state[0] == 1
    prec.update(t, low, done)  # falls below: the timer stops and starts again from zero
    t += 0.1
    for _ in range(20):  # 1.9 s above since the restart
        possible, _ = prec.update(t, high, done)
        t += 0.1
    assert not possible[0]
    possible, _ = prec.update(t, high, done)  # 2.0 s: freed
    assert possible[0] and prec.state[0] == 3
    # a free piece stays free; a photographed piece is no longer possible
    possible, working = prec.update(t + 0.1, low, np.array([1.0, 0, 0]))
    assert working == -1 and list(possible) == [False, True, True]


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
