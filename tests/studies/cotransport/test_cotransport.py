"""The co-transport scenario (issue #8): demonstrations, participants, closed loop, plans."""

from __future__ import annotations

import numpy as np
import pytest

from replay.engine import run_closed_loop
from replay.log import POSE_COLUMNS, WRENCH_COLUMNS
from replay.metrics.cotransport import collab_ratio
from replay.pipelines import make_pipeline
from replay.pipelines.base import Command, Intent, Pipeline
from replay.scenarios import closed_loop_for
from replay.studies.cotransport import scenario as ct
from replay.studies.cotransport.human import REACH_M


@pytest.fixture(scope="module")
def demos() -> dict[tuple[int, int], object]:
    return {(p, t): ct.synthesize(p, t, 0, "demo") for p in (1, 2, 3, 4) for t in (1, 2, 3, 5)}


class _NoIntent:
    def reset(self, ctx) -> None:
        pass

    def update(self, t_ns, obs) -> Intent:
        return Intent()


class _Fixed:
    """A controller commanding one target (NaN: none, the pure admittance)."""

    def __init__(self, target) -> None:
        self.target = np.asarray(target, dtype=float)

    def reset(self, ctx) -> None:
        pass

    def command(self, t_ns, obs, intent) -> Command:
        return Command(target=self.target.copy())


def _pipeline(target) -> Pipeline:
    return Pipeline("fixed", _NoIntent(), _Fixed(target), ("robot/state",))


def _closed(meta: dict, target, seed: int, pipeline: Pipeline | None = None):
    world, human, task = ct.closed_loop_setup(meta, 0)
    pipe = pipeline if pipeline is not None else _pipeline(target)
    return run_closed_loop(world, human, pipe, task, ct.CONTROL_HZ, seed=seed, max_s=ct.MAX_S, metadata=meta)


def _force(log) -> float:
    return float(np.mean(np.hypot(*log["human/wrench"].values[:, :2].T)))


def test_demo_streams_rates_columns_metadata(demos) -> None:
    log = demos[(2, 3)]
    assert set(log.streams) == {
        "human/wrench", "robot/wrench", "robot/ee_pose", "robot/state", "truth/human_target",
        "truth/target_index",
    }  # fmt: skip
    assert log["robot/wrench"].columns == WRENCH_COLUMNS and log["robot/wrench"].rate_hz() == pytest.approx(
        1000.0
    )
    assert 0.15 <= log.metadata["demonstrator"]["latency_s"] <= 0.25 and "partner" not in log.metadata
    assert log["human/wrench"].columns == WRENCH_COLUMNS and log["human/wrench"].frame == "world"
    assert log["robot/ee_pose"].columns == POSE_COLUMNS
    assert log["robot/state"].columns == ct.STATE_COLUMNS
    assert log["truth/human_target"].columns == ("x", "y", "z")
    assert log["truth/target_index"].columns == ("index",)
    assert log["human/wrench"].rate_hz() == pytest.approx(1000.0)
    for name in ("robot/ee_pose", "robot/state", "truth/human_target", "truth/target_index"):
        assert log[name].rate_hz() == pytest.approx(100.0)
    # the 6-D rotation: unit, orthogonal columns agreeing with the quaternion's heading
    st, q = log["robot/state"].values, log["robot/ee_pose"].values
    assert np.allclose(np.linalg.norm(st[:, 3:6], axis=1), 1.0)
    assert np.allclose(np.sum(st[:, 3:6] * st[:, 6:9], axis=1), 0.0)
    assert np.allclose(np.arctan2(st[:, 4], st[:, 3]), 2 * np.arctan2(q[:, 5], q[:, 6]))
    m = log.metadata
    assert (m["scenario"], m["participant"], m["trial"], m["seed"]) == ("cotransport", 2, 3, 0)
    assert m["style"] == "firm" and m["condition"] == "demo" and m["log_id"] == "cotransport-p02-t003"
    kinds = [e.kind for e in log.events]
    assert "trial_start" in [e.kind for e in log.events if e.t_ns == log.start_ns]
    assert kinds[-1] == "trial_end" and kinds.count("trial_end") == 1
    assert {"target", "reached"} <= set(kinds)


def test_split_rule_and_bad_condition() -> None:
    assert [ct.metadata(1, t, 0, "demo")["split"] for t in range(1, 11)] == ["train"] * 4 + ["test"] + [
        "train"
    ] * 4 + ["test"]
    with pytest.raises(ValueError, match="demo:video"):
        ct.synthesize(1, 1, 0, "demo:video")


def test_deterministic_and_trials_differ(demos) -> None:
    again = ct.synthesize(2, 3, 0, "demo")
    assert again == demos[(2, 3)]
    a, b, c = demos[(2, 3)], demos[(2, 2)], demos[(3, 3)]
    assert not np.array_equal(a["truth/human_target"].values[0], b["truth/human_target"].values[0])
    assert a.metadata["plan"] != c.metadata["plan"]
    assert ct.synthesize(2, 3, 1, "demo").metadata["plan"] != a.metadata["plan"]


def test_teleoperated_demonstrations_reach_every_goal(demos) -> None:
    for log in demos.values():
        plan = log.metadata["plan"]
        goals = [r["goal"] for r in plan["reaches"]]
        reached = [e.data["index"] for e in log.events if e.kind == "reached"]
        assert reached == goals
        end = [e for e in log.events if e.kind == "trial_end"][0]
        assert end.data["reason"] == "done"
        pose = log["robot/ee_pose"]
        for e in log.events:
            if e.kind == "reached":  # the grasp point at the goal when the person says so
                i = np.searchsorted(pose.t_ns, e.t_ns, side="right") - 1
                gx, gy, _ = plan["targets"][e.data["index"]]
                assert np.hypot(pose.values[i, 0] - gx, pose.values[i, 1] - gy) < REACH_M + 0.005
        gx, gy, _ = plan["targets"][goals[-1]]
        assert np.hypot(pose.values[-1, 0] - gx, pose.values[-1, 1] - gy) < 0.03
        assert abs(pose.values[:, 2] - ct.Z_HOLD_M).max() < 0.005


def test_change_of_mind_changes_the_target_mid_reach(demos) -> None:
    found, mid = 0, 0
    for log in demos.values():
        truth, pose = log["truth/human_target"], log["robot/ee_pose"]
        targets = log.metadata["plan"]["targets"]
        for e in (e for e in log.events if e.kind == "change_of_mind"):
            i = np.searchsorted(truth.t_ns, e.t_ns)
            dx, dy, _ = targets[e.data["from"]]
            gx, gy, _ = targets[e.data["to"]]
            assert np.allclose(truth.values[i - 1, :2], [dx, dy])  # the decoy until then ...
            assert np.allclose(truth.values[i + 1, :2], [gx, gy])  # ... the goal after
            # mid-reach: away from the decoy and still moving (the teleoperator, faster than the
            # hesitant participant, sometimes brings the tray to a decoy before the switch)
            away = np.hypot(pose.values[i, 0] - dx, pose.values[i, 1] - dy) > REACH_M
            moving = np.hypot(*(pose.values[i + 1, :2] - pose.values[i - 1, :2])) / 0.02 > 0.05
            mid += int(away and moving)
            found += 1
    assert found >= 3 and mid >= 0.75 * found


def test_styles_differ(demos) -> None:
    def peak(p: int) -> float:
        return float(
            np.mean([np.abs(demos[(p, t)]["human/wrench"].values[:, :2]).max() for t in (1, 2, 3, 5)])
        )

    def roughness(p: int) -> float:  # the force's millisecond-to-millisecond change (tremor)
        return float(
            np.mean([np.std(np.diff(demos[(p, t)]["human/wrench"].values[:, 0])) for t in (1, 2, 3, 5)])
        )

    def duration(p: int) -> float:
        return float(np.mean([(demos[(p, t)].end_ns - demos[(p, t)].start_ns) * 1e-9 for t in (1, 2, 3, 5)]))

    styles = {p: demos[(p, 1)].metadata["style"] for p in (1, 2, 3, 4)}
    assert styles == {1: "gentle", 2: "firm", 3: "jerky", 4: "hesitant"}
    assert peak(2) > 2.0 * peak(1)  # firm pushes harder
    assert roughness(3) > 1.5 * max(roughness(p) for p in (1, 2, 4))  # jerky is noisy
    assert duration(4) > 1.3 * max(duration(p) for p in (1, 2, 3))  # hesitant is slow


def test_demo_equals_closed_loop_with_the_teleoperator(demos) -> None:
    log = demos[(1, 2)]
    teleop = make_pipeline("ct-teleop", **log.metadata["demonstrator"])
    run = _closed(dict(log.metadata), None, ct.run_seed(1, 2, 0), teleop)
    world = run.world
    assert world.end_ns == log.end_ns
    demo_pose = log["robot/ee_pose"]
    i = np.searchsorted(demo_pose.t_ns, world["robot/ee_pose"].t_ns)
    assert np.array_equal(demo_pose.t_ns[i], world["robot/ee_pose"].t_ns)
    assert np.allclose(demo_pose.values[i], world["robot/ee_pose"].values, atol=1e-12)
    for name in ("human/wrench", "robot/wrench"):
        w = log[name]
        j = np.searchsorted(w.t_ns, world[name].t_ns)
        assert np.allclose(w.values[j], world[name].values, atol=1e-12)
    assert [e.kind for e in world.events] == [e.kind for e in log.events]


def test_bad_robot_costs_the_person_force_and_time(demos) -> None:
    meta = dict(ct.synthesize(2, 101, 0, "plan").metadata)
    good = _closed(meta, [np.nan] * 3, 7).world
    start = meta["scenario_description"]["start"]
    bad = _closed(meta, start, 7).world  # a robot that keeps pulling the tray back to the start

    force = _force

    def seconds(log) -> float:
        return (log.end_ns - log.start_ns) * 1e-9

    assert [e.data["reason"] for e in good.events if e.kind == "trial_end"] == ["done"]
    assert seconds(bad) > seconds(good) + 2.0
    assert force(bad) > 1.5 * force(good)


def test_plan_log_round_trips_through_closed_loop_setup(demos) -> None:
    plan = ct.synthesize(3, 5, 0, "plan")
    assert plan.metadata["condition"] == "plan" and plan.metadata["split"] == "test"
    assert plan.metadata["plan"] == demos[(3, 5)].metadata["plan"]
    assert plan["robot/state"].columns == ct.STATE_COLUMNS and len(plan["robot/state"]) == 1
    scen, world, human, task = closed_loop_for(dict(plan.metadata), 0)
    assert scen.name == "cotransport" and scen.rate_hz == 50.0 and scen.max_s == ct.MAX_S
    assert human.plan == ct.closed_loop_setup(dict(demos[(3, 5)].metadata))[1].plan
    assert np.allclose(plan["robot/ee_pose"].values[0, :2], task["start"][:2])


def test_images_condition() -> None:
    log = ct.synthesize(1, 1, 0, "demo:images")
    cam = log["camera/top"]
    assert cam.values.shape[1] == 576 and cam.columns[0] == "px[0]" and cam.columns[-1] == "px[575]"
    assert cam.rate_hz() == pytest.approx(15.0, rel=0.01)
    assert cam.values.min() >= 0.0 and cam.values.max() <= 1.0
    bright = cam.values > 0.6
    assert bright.any(axis=1).all()  # the tray is in every frame
    img = cam.values.reshape(-1, 24, 24)
    rows, cols = np.mgrid[0:24, 0:24]
    w = np.where(img > 0.6, img, 0.0)
    cy = (w * cols).sum(axis=(1, 2)) / w.sum(axis=(1, 2))
    assert cy.max() - cy.min() > 2.0  # the tray moves across the image (pixels)
    dims = (cam.values > 0.2) & (cam.values < 0.5)
    assert dims[0].sum() >= 3  # the dim target spots
    rest = ct.synthesize(1, 1, 0, "demo")
    assert all(log[k] == rest[k] for k in rest.streams)


def _push(target, fx: float, fy: float, seconds: float = 3.0):
    """The world under a constant planar push (a far desired point, the force at its limit)."""
    import dataclasses

    from replay.pipelines.base import Context
    from replay.studies.cotransport.human import HumanAction, rest_coef

    params = dataclasses.replace(
        ct.participant_params(1, 0), force_max_n=float(np.hypot(fx, fy)), tremor_n=0.0,
        wrist_tremor_nm=0.0, damping=0.0, feedforward=0.0,
    )  # fmt: skip
    plan = ct.plan_trial(params, 1, 1, 0)
    world = ct.CotransportWorld(plan)
    s = world.reset(Context({}, {}, np.random.default_rng(0), 20_000_000))
    far = (s.x + 1e4 * fx, s.y + 1e4 * fy, 0.0)
    action = HumanAction(0, 0.0, 0.0, 0, 1.0, rest_coef(far), params, (), False)
    start = (s.x, s.y)
    for _ in range(int(seconds * ct.CONTROL_HZ)):
        s = world.step(s, Command(target=np.asarray(target, dtype=float)), action, 20_000_000)
    return s, start


def test_world_admittance_and_impedance_physics() -> None:
    s, _ = _push([np.nan] * 3, 10.0, 0.0)  # admittance: v = F / B_ADM once settled
    assert s.vx == pytest.approx(10.0 / 25.0, rel=0.01) and abs(s.vy) < 1e-6
    assert s.z == pytest.approx(ct.Z_HOLD_M + 5.0 / 10000.0, abs=2e-4)  # the lift on the height spring
    s, start = _push([np.nan] * 3, 0.0, 8.0)
    assert s.wrench[5] == pytest.approx(ct.GRIP_M * 8.0, abs=0.2)  # tz = r x F at the grasp point
    assert s.wrench[1] == pytest.approx(8.0, abs=0.6)
    s, start = _push([0.0, 0.0, ct.Z_HOLD_M], 0.0, 9.0)  # impedance: held at F / K_IMP off the reference
    s0, _ = _push([0.0, 0.0, ct.Z_HOLD_M], 0.0, 0.0)
    assert s.y - s0.y == pytest.approx(9.0 / 300.0, rel=0.02) and abs(s.vy) < 1e-3


def test_wrist_sensor_reads_the_push_through_the_tray() -> None:
    from replay.studies.cotransport.world import TRAY_KG

    log = ct.synthesize(2, 1, 0, "demo")
    h, r = log["human/wrench"].values, log["robot/wrench"].values
    v = log["robot/ee_pose"].values[:, :2]
    acc = np.gradient(np.gradient(v, 0.01, axis=0), 0.01, axis=0)  # 100 Hz poses
    k = np.arange(0, len(h), 10)[: len(acc)]
    # the sensor reads the person's push less the tray's inertia (m a), plus offset and noise
    resid = r[k, :2] - (h[k, :2] - TRAY_KG * acc)
    assert np.abs(np.median(resid, axis=0)).max() <= 0.5 + 0.1  # the per-trial offset
    assert np.std(resid - np.median(resid, axis=0), axis=0).max() < 1.0
    inertia = np.abs(h[k, :2] - r[k, :2] - np.median(h[k, :2] - r[k, :2], axis=0)).max()
    assert inertia > 1.0  # it is not the person's force: accelerating the tray shows in it
    again = ct.synthesize(2, 1, 0, "demo")
    assert np.array_equal(again["robot/wrench"].values, r)


def test_a_partner_that_leads_lowers_the_force_one_that_holds_raises_it() -> None:
    oracle_f, hold_f, oracle_r, hold_r = [], [], [], []
    for p in (1, 2, 3, 4):
        meta = dict(ct.synthesize(p, 101, 0, "plan").metadata)
        speed = meta["human_model"]["speed_m_s"]
        oracle = make_pipeline("ct-teleop", latency_s=0.0, speed_m_s=speed, compliance=0.0)
        a = _closed(meta, None, 7, oracle).world
        b = _closed(meta, None, 7, make_pipeline("ct-hold", execute=0)).world
        oracle_f.append(_force(a))
        hold_f.append(_force(b))
        oracle_r.append(collab_ratio(a))
        hold_r.append(collab_ratio(b))
        assert _force(a) < 0.6 * _force(b)  # per participant
    assert np.mean(oracle_r) > np.mean(hold_r) + 20.0
    # a robot that holds at each re-plan follows the push: a high ratio, but still more force
    meta = dict(ct.synthesize(2, 101, 0, "plan").metadata)
    sticky = _closed(meta, None, 7, make_pipeline("ct-hold")).world
    oracle = make_pipeline(
        "ct-teleop", latency_s=0.0, speed_m_s=meta["human_model"]["speed_m_s"], compliance=0.0
    )
    assert _force(sticky) > 1.5 * _force(_closed(meta, None, 7, oracle).world)


def test_partner_knobs_are_stored_and_re_simulated() -> None:
    log = ct.synthesize(1, 101, 0, "plan", partner={"replan": 1.4, "stiffness": 0.6})
    assert log.metadata["partner"] == {"replan": 1.4, "stiffness": 0.6}
    base = ct.synthesize(1, 101, 0, "plan")
    assert "partner" not in base.metadata
    hm, hb = log.metadata["human_model"], base.metadata["human_model"]
    assert hm["stiffness"] == pytest.approx(0.6 * hb["stiffness"]) and hm["replan_s"] == pytest.approx(
        1.4 * hb["replan_s"]
    )
    _, human, _ = ct.closed_loop_setup(dict(log.metadata), 0)
    assert human.params.stiffness == pytest.approx(hm["stiffness"])
    assert ct.SCENARIO.partner.keys() == {"replan", "stiffness", "speed"}
    with pytest.raises(ValueError, match="'lazy'.*replan"):
        ct.synthesize(1, 1, 0, "demo", partner={"lazy": 2.0})
    # the knob changes the behaviour: a person who re-plans less often lets errors grow longer
    # between corrections and pushes harder on a robot that holds at each re-plan
    for p in (1, 2):
        force = {}
        for k in (0.7, 1.4):
            meta = dict(ct.synthesize(p, 101, 0, "plan", partner={"replan": k}).metadata)
            force[k] = _force(_closed(meta, None, 7, make_pipeline("ct-hold")).world)
        assert force[1.4] > 1.1 * force[0.7], p


def test_minimum_jerk_replanning_starts_in_the_current_state() -> None:
    from replay.studies.cotransport.minjerk import evaluate, quintic

    p0, v0, a0 = np.array([0.1, -0.2]), np.array([0.3, 0.1]), np.array([1.0, -0.5])
    goal = np.array([0.4, 0.2])
    c = quintic(p0, v0, a0, goal, 1.5)
    p, v, a = evaluate(c, 1.5, 0.0)
    assert np.allclose(p, p0) and np.allclose(v, v0) and np.allclose(a, a0)
    p, v, a = evaluate(c, 1.5, 1.5)
    assert np.allclose(p, goal) and np.allclose(v, 0.0) and np.allclose(a, 0.0)
    p, v, _ = evaluate(quintic(0.0, 0.0, 0.0, 1.0, 1.0), 1.0, 0.5)
    assert p == pytest.approx(0.5) and v == pytest.approx(1.875)  # Flash & Hogan's peak speed


def test_demonstrations_stay_in_the_work_area_and_finish() -> None:
    # a teleoperator re-planning mid-movement once extrapolated its old plan and threw the tray
    for p in (1, 2, 3, 4):
        for t in range(6, 16):
            log = ct.synthesize(p, t, 0, "demo")
            xy = log["robot/ee_pose"].values[:, :2]
            assert np.abs(xy).max() < 0.6, (p, t)
            assert [e.data["reason"] for e in log.events if e.kind == "trial_end"] == ["done"], (p, t)
            assert np.abs(log["robot/wrench"].values[:, :2]).max() < 80.0, (p, t)
