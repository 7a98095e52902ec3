"""The co-transport baselines (hold, known admittance) and the teleoperating demonstrator."""

from __future__ import annotations

import numpy as np
import pytest

from replay.pipelines import make_pipeline
from replay.pipelines.base import Context, Observation

DT = 20_000_000  # 50 Hz


def _obs(t: int, x: float, fx: float = 0.0, target: tuple[float, float] | None = None) -> Observation:
    state = np.array([x, 0.0, 0.25, 1, 0, 0, 0, 1, 0])
    values = {
        "robot/state": state,
        "robot/ee_pose": np.array([x, 0.0, 0.25, 0, 0, 0, 1.0]),
        "robot/wrench": np.array([fx, 0, 0, 0, 0, 0.0]),
    }
    if target is not None:
        values["truth/human_target"] = np.array([*target, 0.25])
    return Observation(t, values, dict.fromkeys(values, t))


def _ctx() -> Context:
    return Context({}, {}, np.random.default_rng(0), DT)


def _targets(pipe, xs, **kw) -> np.ndarray:
    pipe.reset(_ctx())
    return np.array([pipe.step(i * DT, _obs(i * DT, x, **kw))[1].target for i, x in enumerate(xs)])


def test_hold_holds_at_each_replan_or_for_good():
    xs = 0.01 * np.arange(12)
    held = _targets(make_pipeline("ct-hold", execute=4), xs)[:, 0]
    np.testing.assert_allclose(held, np.repeat(xs[::4], 4))
    still = _targets(make_pipeline("ct-hold", execute=0), xs)[:, 0]
    assert np.all(still == 0.0)
    with pytest.raises(ValueError, match="execute"):
        make_pipeline("ct-hold", execute=-1)


def test_known_admittance_moves_the_held_force_over_damping_between_replans():
    t = _targets(make_pipeline("ct-admittance", execute=1), [0.1] * 5, fx=10.0)
    # the causal filter starts at the first sample's steady state: 10 N / 25 N·s/m for 20 ms
    np.testing.assert_allclose(t[:, 0], 0.1 + 10.0 / 25.0 * 0.02)
    assert np.all(t[:, 1] == 0.0) and np.all(t[:, 2] == 0.25)
    xs = 0.01 * np.arange(8)
    t = _targets(make_pipeline("ct-admittance", execute=4), xs, fx=10.0)[:, 0]
    step = 10.0 / 25.0 * 0.02
    want = np.repeat(xs[::4], 4) + step * np.tile(np.arange(1, 5), 2)  # from each re-plan's position
    np.testing.assert_allclose(t, want)
    with pytest.raises(ValueError, match="execute"):
        make_pipeline("ct-admittance", execute=0)


def test_teleoperator_learns_the_goal_late_and_plans_its_own_way():
    late = make_pipeline("ct-teleop", latency_s=0.2, speed_m_s=0.3, compliance=0.0)
    now = make_pipeline("ct-teleop", latency_s=0.0, speed_m_s=0.3, compliance=0.0)
    a = _targets(late, [0.0] * 40, target=(0.3, 0.0))[:, 0]
    b = _targets(now, [0.0] * 40, target=(0.3, 0.0))[:, 0]
    assert np.all(a[:10] == 0.0) and a[12] > 0.0  # 10 ticks (0.2 s) before it starts
    assert b[1] > 0.0 and np.all(np.diff(b) >= 0) and b[-1] <= 0.3 + 1e-9
    np.testing.assert_allclose(a[10:], b[: len(a) - 10], atol=1e-12)  # the same plan, 0.2 s late
    # a push along its way hurries it; the pace doubles at `compliance` newtons
    pushed = _targets(make_pipeline("ct-teleop", latency_s=0.0, compliance=10.0), [0.0] * 20, fx=10.0,
                      target=(0.3, 0.0))[:, 0]  # fmt: skip
    assert pushed[10] > b[10] * 1.5
