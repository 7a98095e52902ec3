"""Assembly world, human model, synthesis, closed loop and metrics (issue #7)."""

from __future__ import annotations

import numpy as np
import pytest

from replay.engine import run_closed_loop, run_open_loop, scenario_from_log
from replay.log import Event, Log, Stream
from replay.metrics.registry import metrics
from replay.pipelines import make_pipeline
from replay.pipelines.base import Command, Context
from replay.run import Run, RunConfig
from replay.scenarios import closed_loop_for, scenarios
from replay.studies.assembly.scenario import (
    CONTROL_HZ,
    TABLE1,
    AssemblyWorld,
    HandAction,
    _home_q,
    description,
    ee_pose,
    follow_twist,
    participant,
    synthesize,
)


@pytest.fixture(scope="module")
def log() -> Log:
    return synthesize(participant=3, trial=1, seed=0)


def _closed(log: Log, name: str, **params) -> Run:
    scen, world, human, task = closed_loop_for(dict(log.metadata), 0)
    return run_closed_loop(
        world, human, make_pipeline(name, **params), task, scen.rate_hz, 0, scen.max_s, dict(log.metadata)
    )


def test_table1_and_description():
    assert [TABLE1[k][1] for k in ("WP1", "WP2", "WP3", "WP4")] == [1, 3, 2, 1]
    d = description()
    assert list(d["objects"]) == ["WP1", "WP2", "WP3", "WP4"]
    assert d["goal_poses"]["WP2"][2] == pytest.approx(d["objects"]["WP2"][2] + 0.15)
    moved = description({"WP1": (0.0, 0.1, 0.0), "WP2": (0.2, 0.1, 0.0)})
    assert moved["objects"]["WP1"] == [0.0, 0.1, 0.0] and moved["constraints"] == {"WP1": 1, "WP2": 3}
    assert "assembly" in scenarios() and scenarios()["assembly"].rate_hz == CONTROL_HZ


def test_synthesize_is_deterministic(log):
    again = synthesize(participant=3, trial=1, seed=0)
    assert sorted(log.streams) == sorted(again.streams)
    for name, s in log.streams.items():
        np.testing.assert_array_equal(s.t_ns, again[name].t_ns)
        np.testing.assert_array_equal(s.values, again[name].values)
        assert s.columns == again[name].columns
    assert log.events == again.events and log.metadata == again.metadata
    other = synthesize(participant=4, trial=1, seed=0)
    assert [(e.t_ns, e.data) for e in other.events] != [(e.t_ns, e.data) for e in log.events]


def test_a_trial_completes_every_task_in_order(log):
    kinds = [(e.kind, e.data.get("object"), e.data.get("by")) for e in log.events]
    assert kinds[0][0] == "trial_start" and kinds[-1][0] == "trial_end"
    for wp in ("WP1", "WP2", "WP3", "WP4"):
        assert ("done", wp, "human") in kinds and ("done", wp, "robot") in kinds
    for name in ("hand/pose", "robot/ee_pose", "task/constraints", "task/min_times", "objects/WP1/pose"):
        assert name in log.streams
    assert scenario_from_log(log)["objects"]["WP3"] == pytest.approx([0.06, 0.0, 0.02])


def test_participants_choose_different_orders():
    orders = {participant(p).order for p in range(1, 16)}
    assert len(orders) >= 5


def test_human_waits_for_the_photo_of_a_human_constrained_piece(log):
    t = {(e.kind, e.data.get("object"), e.data.get("by")): e.t_ns for e in log.events}
    assert t[("work_start", "WP3", "human")] > t[("done", "WP3", "robot")]


def test_the_kinova_follows_a_twist():
    q = np.array(_home_q())
    start = ee_pose(q)
    twist = np.array([0.05, 0.0, 0.0, 0.0, 0.0, 0.0])
    for _ in range(10):
        q = follow_twist(q, twist, 0.1)
    moved = ee_pose(q)[:3] - start[:3]
    np.testing.assert_allclose(moved, [0.05, 0.0, 0.0], atol=5e-3)  # first-order steps, damped


def test_world_takes_a_photo_after_hovering():
    task = description()
    world = AssemblyWorld(task, noise_m=0.0)
    state = world.reset(Context(task, {}, np.random.default_rng(0), int(1e8)))
    goal = np.array(task["goal_poses"]["WP2"])
    idle = HandAction(np.array([0.0, -0.35, 0.05]), 2)
    for _ in range(200):  # steer the end effector onto WP2's goal pose
        ee = np.array(state.ee)
        from replay.pipelines.assembly import twist_to

        state = world.step(state, Command(twist_to(goal, ee, 1.5, 0.15, 0.6)), idle, int(1e8))
        if state.robot_done[1]:
            break
    assert state.robot_done == (False, True, False, False)
    assert any(e.kind == "done" and e.data == {"object": "WP2", "by": "robot"} for e in state.events)


@pytest.mark.parametrize("name", ["assembly-hindsight", "assembly-fixed-sequence"])
def test_both_algorithms_respect_the_constraints_in_closed_loop(log, name):
    run = _closed(log, name)
    m = metrics()
    assert m["constraint_violations"](run) == 0
    assert any(e.kind == "trial_end" for e in run.world.events)
    assert 0 <= m["robot_idle_pct"](run) <= 100 and 0 <= m["human_idle_pct"](run) <= 100
    assert m["min_hand_robot_distance"](run) > 0.05
    assert "debug/constraints" in run.outputs.streams


def test_a_robot_that_ignores_constraints_is_caught():
    m = metrics()
    total = 0.0
    for p in (1, 2, 3):
        log = synthesize(participant=p, seed=0, condition="assembly-fixed-sequence")
        total += m["constraint_violations"](_closed(log, "assembly-hindsight", ignore_constraints=True))
        for name in ("assembly-hindsight", "assembly-fixed-sequence"):
            assert m["constraint_violations"](_closed(log, name)) == 0
    assert total > 0


def test_hindsight_leaves_the_robot_less_idle_than_the_fixed_sequence():
    m = metrics()
    idle = {"assembly-hindsight": [], "assembly-fixed-sequence": []}
    for p in range(1, 6):
        log = synthesize(participant=p, seed=0)
        for name in idle:
            idle[name].append(m["robot_idle_pct"](_closed(log, name)))
    assert np.mean(idle["assembly-hindsight"]) < np.mean(idle["assembly-fixed-sequence"])


def test_open_loop_replay_of_an_assembly_log(log):
    run = run_open_loop(log, make_pipeline("assembly-hindsight"), rate_hz=CONTROL_HZ)
    probs = run.outputs["intent/probs"]
    assert probs.columns == ("WP1", "WP2", "WP3", "WP4")
    # while the human works on a piece, the belief puts it above 0.9
    start = next(e for e in log.events if e.kind == "work_start")
    i = np.searchsorted(probs.t_ns, start.t_ns + int(2e9))
    assert probs.values[i, probs.columns.index(start.data["object"])] > 0.9


def _run(world_streams, events) -> Run:
    w = Log.from_streams(world_streams, events, metadata={"log_id": "x"})
    return Run(RunConfig("p", 0, 10.0), Log.from_streams([], []), w)


def test_idle_shares_and_violations_on_a_hand_made_run():
    t = np.arange(10, dtype=np.int64) * int(1e8)
    act = Stream("robot/activity", t, np.array([0, 0, 1, 1, 2, 2, 0, 1, 1, 0.0]), ("activity",))
    phase = Stream("human/phase", t, np.array([2, 0, 1, 1, 1, 1, 1, 2, 3, 3.0]), ("phase",))
    cons = Stream("task/constraints", t[:1], np.array([[1.0, 2.0]]), ("A", "B"))
    ev = [
        Event(0, "trial_start", {}),
        Event(int(2e8), "done", {"object": "A", "by": "robot"}),  # before the human: a violation
        Event(int(3e8), "done", {"object": "A", "by": "human"}),
        Event(int(4e8), "done", {"object": "B", "by": "robot"}),
        Event(int(5e8), "work_start", {"object": "B", "by": "human"}),  # after the photo: fine
        Event(int(8e8), "trial_end", {}),
    ]
    run = _run([act, phase, cons], ev)
    m = metrics()
    assert m["robot_idle_pct"](run) == pytest.approx(100 * 3 / 8)  # ticks 0..7: 0, 1, 6 idle
    assert m["human_idle_pct"](run) == pytest.approx(100 * 2 / 8)  # ticks 0 and 7
    assert m["constraint_violations"](run) == 1
    ev[4] = Event(int(1e8), "work_start", {"object": "B", "by": "human"})
    # B started before its photo, and then photographed while the human worked on it
    assert m["constraint_violations"](_run([act, phase, cons], ev)) == 3
    assert np.isnan(m["constraint_violations"](_run([act], ev)))
    # the hand's start delay (phase 4) is not idle
    before = Stream("human/phase", t, np.array([4, 4, 1, 1, 1, 1, 1, 2, 3, 3.0]), ("phase",))
    assert m["human_idle_pct"](_run([act, before, cons], ev)) == pytest.approx(100 * 1 / 8)
    assert m["same_piece_conflicts"](run) == 0
    blocked = [*ev, Event(int(6e8), "same_piece", {"object": "B", "blocked": "robot"})]
    assert m["same_piece_conflicts"](_run([act, phase, cons], blocked)) == 1


def test_rerun_view_colours_pieces_and_draws_the_belief(log, tmp_path):
    from rerun.chunk import RrdReader

    from replay.studies.assembly.viz import DONE_COLOR, STATE_COLORS
    from replay.viz import blueprint_for, run_to_rrd

    run = _closed(log, "assembly-hindsight")
    path = run_to_rrd(run, tmp_path / "asm.rrd")
    rows: dict[str, list] = {}
    for chunk in RrdReader(path).stream():
        if not chunk.is_static:
            batch = chunk.to_record_batch()
            rows.setdefault(chunk.entity_path, []).append(batch)
    assert {"/world/workpieces", "/assembly/goal_probs", "/world/run/goal", "/assembly/events"} <= set(rows)

    def rgba(c):
        return (c[0] << 24) | (c[1] << 16) | (c[2] << 8) | 255

    colors = [r for b in rows["/world/workpieces"] for r in b["Boxes3D:colors"].to_pylist()]
    assert colors[0] == [rgba(STATE_COLORS[k]) for k in (1, 3, 2, 1)]  # WP1 robot, WP2 free, WP3 human, WP4
    assert colors[-1] == [rgba(DONE_COLOR)] * 4
    bars = [r for b in rows["/assembly/goal_probs"] for r in b["BarChart:values"].to_pylist()]
    assert len(bars) == len(run.outputs["intent/probs"]) and bars[50][0]["shape"] == [4]
    from replay.studies.assembly.viz import views

    assert [v.name for v in views(run.world, run)] == ["goal probabilities", "assembly events"]
    blueprint_for(run.world, run)  # builds with the extra views


def test_the_survey_scale_has_eight_items_four_reversed():
    from pathlib import Path

    from replay.report.questionnaire import load_scales

    (scale,) = load_scales(Path(__file__).parents[3] / "fixtures" / "assembly_survey.toml")
    assert len(scale.items) == 8 and len(scale.reverse) == 4 and (scale.low, scale.high) == (1, 7)


def test_oneway_anova_with_the_paired_alternative():
    import pandas as pd

    from replay import stats
    from replay.report.summary import test_between

    rng = np.random.default_rng(1)
    a = rng.normal(40, 5, 15)
    b = a + 20 + rng.normal(0, 3, 15)
    agg = pd.DataFrame(
        {
            "unit": [str(i) for i in range(15)] * 2,
            "pipeline": ["x"] * 15 + ["y"] * 15,
            "metric": "m",
            "value": np.concatenate([a, b]),
        }
    )
    res = test_between(agg, "m", ["x", "y"], "anova-oneway")
    long = agg.rename(columns={"value": "v"})
    expect = stats.anova_oneway(long, dv="v", between="pipeline")
    assert res["test"] == "Anova" and res["detail"]["F"] == pytest.approx(expect.F)
    assert res["detail"]["df1"] == 1 and res["detail"]["df2"] == 28
    assert "paired alternative" in res["report"] and res["paired"]["test"] in ("paired t", "Wilcoxon")


def test_the_preset_end_to_end_shrunk(tmp_path):
    import json

    from replay.study import get_study
    from replay.study_run import run_study

    p = get_study("assembly")
    assert (p.participants, p.closed_loop, p.order, p.analysis) == (15, True, "random", "anova-oneway")
    run_study("assembly", tmp_path, participants=3, progress=False)
    design = json.loads((tmp_path / "design.json").read_text())
    assert sorted(design["condition_order"]) == ["1", "2", "3"]
    assert all(sorted(v) == sorted(p.pipeline_names()) for v in design["condition_order"].values())
    report = (tmp_path / "report.md").read_text()
    assert "42.3" in report and "81.8" in report and "constraint_violations" in report
    summary = json.loads((tmp_path / "summary.json").read_text())
    cells = summary["metrics"]["constraint_violations"]["cells"]
    assert all(c["mean"] == 0 for c in cells)


def test_the_bench_section_reports_speed_and_violations(tmp_path):
    from replay.studies.assembly.bench import assembly_benchmark, summary_lines

    res = assembly_benchmark(tmp_path, repeats=1, participants=2, progress=False)
    assert res["runs"] == 4 and res["constraint_violations"] == 0
    assert res["x_realtime"] > 0 and res["sweep_x_realtime"] >= res["x_realtime"]
    assert "assembly preset" in summary_lines(res)[0]


def test_a_log_without_a_description_is_read_from_its_streams(log):
    bare = Log.from_streams(
        list(log.streams.values()),
        log.events,
        metadata={k: v for k, v in log.metadata.items() if k != "scenario_description"},
    )
    with_desc = run_open_loop(log, make_pipeline("assembly-hindsight"), rate_hz=CONTROL_HZ)
    without = run_open_loop(bare, make_pipeline("assembly-hindsight"), rate_hz=CONTROL_HZ)
    np.testing.assert_array_equal(
        with_desc.outputs["command/target_id"].values, without.outputs["command/target_id"].values
    )
    np.testing.assert_allclose(
        with_desc.outputs["command/twist"].values, without.outputs["command/twist"].values
    )


def _write_recorded(path, log):
    """An MCAP as a real station would record it (Pose, PoseStamped, PoseArray, Int32/Float32
    MultiArray on their own topics), from a synthesised assembly log."""
    from mcap.writer import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    f = open(path, "wb")  # noqa: SIM115
    w = Writer(f)
    w.start(profile="ros2", library="test")
    chans = {}

    def chan(topic, typ):
        if topic not in chans:
            text, _ = ts.generate_msgdef(typ, ros_version=2)
            sid = w.register_schema(typ, "ros2msg", text.encode())
            chans[topic] = w.register_channel(topic, "cdr", sid)
        return chans[topic]

    def pose(v):
        return T["geometry_msgs/msg/Pose"](
            T["geometry_msgs/msg/Point"](*map(float, v[:3])),
            T["geometry_msgs/msg/Quaternion"](*map(float, v[3:7])),
        )

    def header(t):
        return T["std_msgs/msg/Header"](
            T["builtin_interfaces/msg/Time"](int(t // 10**9), int(t % 10**9)), "world"
        )

    def put(topic, typ, t, msg):
        w.add_message(
            chan(topic, typ), log_time=int(t), publish_time=int(t), data=bytes(ts.serialize_cdr(msg, typ))
        )

    pieces = log["task/constraints"].columns
    hand, ee = log["hand/pose"], log["robot/ee_pose"]
    goals = log["task/goal_poses"].values[0].reshape(-1, 7)
    objs = [log[f"objects/{p}/pose"].values[0] for p in pieces]
    layout = T["std_msgs/msg/MultiArrayLayout"]([], 0)
    for i, t in enumerate(hand.t_ns):
        put("/hand_pose", "geometry_msgs/msg/Pose", t, pose(hand.values[i]))
        put(
            "/kinova/ee_pose",
            "geometry_msgs/msg/PoseStamped",
            t,
            T["geometry_msgs/msg/PoseStamped"](header(t), pose(ee.values[i])),
        )
        if i % 10 == 0:
            put(
                "/workpieces",
                "geometry_msgs/msg/PoseArray",
                t,
                T["geometry_msgs/msg/PoseArray"](header(t), [pose(o) for o in objs]),
            )
            put(
                "/robot_goals",
                "geometry_msgs/msg/PoseArray",
                t,
                T["geometry_msgs/msg/PoseArray"](header(t), [pose(g) for g in goals]),
            )
            put(
                "/constraints",
                "std_msgs/msg/Int32MultiArray",
                t,
                T["std_msgs/msg/Int32MultiArray"](layout, log["task/constraints"].values[0].astype(np.int32)),
            )
            put(
                "/min_times",
                "std_msgs/msg/Float32MultiArray",
                t,
                T["std_msgs/msg/Float32MultiArray"](
                    layout, log["task/min_times"].values[0].astype(np.float32)
                ),
            )
    w.finish()
    f.close()


def test_a_recorded_station_log_through_the_mapping(log, tmp_path):
    from pathlib import Path

    from replay.readers import open_log
    from replay.studies.assembly.recorded import from_recorded

    _write_recorded(tmp_path / "station.mcap", log)
    mapping = Path(__file__).parents[3] / "fixtures" / "assembly_mapping.toml"
    rec = from_recorded(open_log(tmp_path / "station.mcap", mapping=mapping))
    assert {"hand/pose", "robot/ee_pose", "objects/WP3/pose", "task/constraints", "task/min_times"} <= set(
        rec.streams
    )
    desc = rec.metadata["scenario_description"]
    assert desc["constraints"] == {"WP1": 1, "WP2": 3, "WP3": 2, "WP4": 1}
    assert desc["min_times"]["WP1"] == pytest.approx(8.0)
    np.testing.assert_allclose(
        desc["goal_poses"]["WP2"], log.metadata["scenario_description"]["goal_poses"]["WP2"]
    )
    a = run_open_loop(rec, make_pipeline("assembly-hindsight"), rate_hz=CONTROL_HZ)
    b = run_open_loop(log, make_pipeline("assembly-hindsight"), rate_hz=CONTROL_HZ)
    np.testing.assert_allclose(a.outputs["intent/probs"].values, b.outputs["intent/probs"].values)
    # without task/robot_done the robot tracks its own photos: the same goals, a tick late at most
    same = a.outputs["command/target_id"].values == b.outputs["command/target_id"].values
    assert same.mean() > 0.95


def test_replay_run_reads_a_recorded_station_through_the_mapping_alone(log, tmp_path):
    """``replay run --mapping`` applies ``from_recorded`` itself: the same beliefs as the
    canonical log's, at the scenario's 10 Hz."""
    from pathlib import Path

    from typer.testing import CliRunner

    from replay.cli import app
    from replay.readers.tabular import read_table
    from replay.readers.writers import write_log

    _write_recorded(tmp_path / "station.mcap", log)
    write_log(log, tmp_path / "canon.mcap", "mcap")
    mapping = Path(__file__).parents[3] / "fixtures" / "assembly_mapping.toml"
    runner = CliRunner()
    args = ["-p", "assembly-hindsight", "--out"]
    rec = runner.invoke(
        app, ["run", str(tmp_path / "station.mcap"), "--mapping", str(mapping), *args, str(tmp_path / "r")]
    )
    assert rec.exit_code == 0, rec.output
    can = runner.invoke(app, ["run", str(tmp_path / "canon.mcap"), *args, str(tmp_path / "c")])
    assert can.exit_code == 0, can.output
    a, b = (read_table(tmp_path / d / "outputs.parquet") for d in ("r", "c"))
    pa, pb = a["intent/probs"], b["intent/probs"]
    assert len(pa) == len(pb) > 0
    assert np.diff(pa.t_ns).min() == 100_000_000  # the scenario's 10 Hz, from the converted log
    np.testing.assert_allclose(pa.values, pb.values)


# -- issue #18: the study's definitions and a person who watches the robot ------------------------


def test_every_hindsight_trial_finishes_with_2cm_tracking_noise():
    """The study's timer (accumulated, freed when it stops, hysteresis) finishes every trial of
    the preset's 15 participants with 2 cm hand-tracking noise; issue #7's timer does not."""
    m = metrics()

    def finished(p, timer):
        log = synthesize(participant=p, seed=0, condition="plan")
        _, _, human, task = closed_loop_for(dict(log.metadata), 0)
        world = AssemblyWorld(task, noise_m=0.02)
        run = run_closed_loop(
            world,
            human,
            make_pipeline("assembly-hindsight", timer=timer),
            task,
            CONTROL_HZ,
            0,
            120.0,
            dict(log.metadata),
        )
        assert m["constraint_violations"](run) == 0
        return any(e.kind == "trial_end" for e in run.world.events)

    assert all(finished(p, "study") for p in range(1, 16))
    assert not all(finished(p, "issue-7") for p in (1, 2, 3))


def _station():
    task = description()
    world = AssemblyWorld(task, noise_m=0.0)
    state = world.reset(Context(task, {}, np.random.default_rng(0), int(1e8)))
    return task, world, state


def _hover(world, state, task, piece, human, ticks):
    from replay.pipelines.assembly import twist_to

    goal = np.array(task["goal_poses"][piece])
    for _ in range(ticks):
        state = world.step(
            state, Command(twist_to(goal, np.array(state.ee), 1.5, 0.15, 0.6)), human, int(1e8)
        )
    return state


def test_one_agent_per_piece_the_robot_waits_while_the_human_works():
    task, world, state = _station()
    at_wp2 = np.array(task["objects"]["WP2"]) + (0.0, -0.03, 0.03)
    state = world.step(state, Command(np.zeros(6)), HandAction(at_wp2, 1, started="WP2"), int(1e8))
    assert state.human_on == 1 and list(world.observe(state).values["task/occupancy"]) == [0, 2, 0, 0]
    state = _hover(world, state, task, "WP2", HandAction(at_wp2, 1), 150)  # the camera over WP2
    assert not state.robot_done[1] and state.robot_blocked == 1
    conflicts = [e.data for e in state.events if e.kind == "same_piece"]
    assert conflicts == [{"object": "WP2", "blocked": "robot"}]  # one episode, counted once
    state = world.step(state, Command(np.zeros(6)), HandAction(at_wp2, 2, finished="WP2"), int(1e8))
    state = _hover(world, state, task, "WP2", HandAction(at_wp2, 2), 12)
    assert state.robot_done[1]  # photographed once the human is done


def test_one_agent_per_piece_the_human_waits_under_the_camera():
    from replay.studies.assembly.human import AssemblyHuman

    task, world, state = _station()
    rest = HandAction(np.array([0.0, -0.35, 0.05]), 2)
    state = _hover(world, state, task, "WP2", rest, 40)
    for _ in range(100):  # hover until the photo is under way
        if state.robot_on == 1:
            break
        state = _hover(world, state, task, "WP2", rest, 1)
    assert state.robot_on == 1 and not state.robot_done[1]
    from replay.studies.assembly.human import Participant

    # a person who does not watch, going for WP2 first
    human = AssemblyHuman(
        Participant(("WP2", "WP4", "WP1", "WP3"), 0.8, (1.1,) * 4, 0.0, 0.0, 0.2, 0.0), task, 0.0
    )
    human.reset(Context(task, {}, np.random.default_rng(0), int(1e8)))
    t0 = state.t_ns
    acts = [human.act(t0 + k * int(1e8), world.observe(state)) for k in range(10)]  # reach 0.8 s
    assert acts[-1].blocked == "WP2" and acts[-1].phase == 2 and not any(a.started for a in acts)
    state = world.step(state, Command(np.zeros(6)), acts[-1], int(1e8))
    assert [e.data for e in state.events if e.kind == "same_piece"] == [{"object": "WP2", "blocked": "human"}]
    # the station refuses a human model that starts on a piece the camera holds
    with pytest.raises(RuntimeError, match="robot holds it"):
        world.step(state, Command(np.zeros(6)), HandAction(acts[-1].position, 1, started="WP2"), int(1e8))


def _seen(human, t0, frames):
    """Feed the person the robot's camera at ``frames`` (xyz per 0.1 s tick) from ``t0`` (s)."""
    from replay.pipelines.base import Observation

    out = None
    for k, xyz in enumerate(frames):
        t = int((t0 + 0.1 * k) * 1e9)
        obs = Observation(
            t, {"robot/ee_pose": np.array([*xyz, 1.0, 0, 0, 0]), "task/robot_done": np.zeros(4)}, {}
        )
        out = human.act(t, obs)
    return out


def _person(watch: float, reaction: float = 0.2):
    from replay.studies.assembly.human import AssemblyHuman, Participant

    task = description()
    human = AssemblyHuman(
        Participant(("WP2", "WP4", "WP1", "WP3"), 1.0, (1.1,) * 4, 0.0, 0.0, reaction, watch), task
    )
    human.reset(Context(task, {}, np.random.default_rng(0), int(1e8)))
    return task, human


def test_a_watching_person_leaves_the_piece_the_robot_heads_for_to_it():
    task = description()
    goal = np.array(task["goal_poses"]["WP2"][:3])
    home = np.array(task["robot_home"])
    frames = [home + (goal - home) * min(1.0, k / 30) for k in range(12)]  # heading for WP2
    _, watching = _person(1.0)
    _, blind = _person(0.0)
    _seen(watching, 0.0, frames)
    _seen(blind, 0.0, frames)
    assert watching.current == "WP4" and blind.current == "WP2"


def test_the_person_sees_the_robot_a_reaction_delay_late():
    from replay.studies.assembly.human import robot_goal

    task, human = _person(1.0, reaction=0.25)
    goals = np.array([task["goal_poses"][g][:3] for g in task["objects"]])
    goal = goals[1]
    home = np.array(task["robot_home"])
    # still until 0.6 s, then heading for WP2: the person's view still shows it still at 0.7 s
    frames = [home] * 7 + [home + (goal - home) * (k / 30) for k in range(1, 5)]
    _seen(human, 0.0, frames)
    assert robot_goal(np.array(frames[-1]), np.array(frames[-3]), 0.2, goals, [True] * 4) == 1
    assert human._robot_target(0.7) == -1 and human._robot_target(1.0) == 1


def test_the_sound_tells_of_a_photo_a_reaction_later_and_without_it_later():
    from replay.pipelines.base import Observation
    from replay.studies.assembly.human import LOOK_S

    task = description()
    cam = np.array(task["goal_poses"]["WP3"][:3])
    for watch, known in ((1.0, 5.0 + 0.2), (0.0, 5.0 + LOOK_S)):
        _, human = _person(watch)
        for k in range(0, 100):  # the camera stays over WP3 after its photo at 5 s
            t = 0.1 * k
            done = np.array([0, 0, 1.0 if t >= 5.0 - 1e-9 else 0, 0])
            obs = Observation(
                int(t * 1e9), {"robot/ee_pose": np.array([*cam, 1, 0, 0, 0]), "task/robot_done": done}, {}
            )
            human._perceive(t, obs)
        assert human.known_at[2] == pytest.approx(known)
    # without the sound, the camera seen leaving tells it sooner
    _, human = _person(0.0)
    for k in range(0, 80):
        t = 0.1 * k
        xyz = cam if t < 5.5 else cam + (0.0, 0.2, 0.2)
        done = np.array([0, 0, 1.0 if t >= 5.0 - 1e-9 else 0, 0])
        human._perceive(
            t,
            Observation(
                int(t * 1e9), {"robot/ee_pose": np.array([*xyz, 1, 0, 0, 0]), "task/robot_done": done}, {}
            ),
        )
    assert 5.5 < human.known_at[2] < 6.0


def test_tracking_noise_is_drawn_per_participant_and_used():
    people = [participant(p) for p in range(1, 16)]
    noise = np.array([q.noise_m for q in people])
    assert 0.012 < noise.min() and noise.max() < 0.035 and 0.017 < np.median(noise) < 0.024
    assert len({round(q.reaction_s, 6) for q in people}) == 15
    assert all(0.15 <= q.reaction_s <= 0.25 and 0.4 <= q.watchfulness <= 1.0 for q in people)
    log = synthesize(participant=2, seed=0, condition="plan")
    _, world, human, _ = closed_loop_for(dict(log.metadata), 0)
    assert world.noise_m == human.person.noise_m == participant(2).noise_m
    task, world, state = _station()
    world = AssemblyWorld(task, noise_m=0.02)
    world.reset(Context(task, {}, np.random.default_rng(3), int(1e8)))
    hands = np.array([world.observe(state).values["hand/pose"][:3] for _ in range(2000)])
    assert np.std(hands - np.array(state.hand), axis=0) == pytest.approx([0.02] * 3, rel=0.08)


def test_the_hand_start_delay_is_its_own_phase_not_waiting(log):
    phase = log.streams["human/phase"].values[:, 0]
    assert list(phase[:5]) == [4] * 5 and 4 not in phase[6:]  # 0.5 s at 10 Hz before the start


def test_partner_knobs_reach_the_closed_loop():
    base = participant(3)
    log = synthesize(participant=3, seed=0, condition="plan", partner={"reaction": 2.0, "watchfulness": 0.0})
    assert log.metadata["partner"] == {"reaction": 2.0, "watchfulness": 0.0}
    _, world, human, _ = closed_loop_for(dict(log.metadata), 0)
    assert human.person.reaction_s == pytest.approx(2 * base.reaction_s) and human.person.watchfulness == 0.0
    assert human.person.order == base.order and world.noise_m == base.noise_m
    noisy = participant(3, partner={"tracking_noise": 1.5})
    assert noisy.noise_m == pytest.approx(1.5 * base.noise_m)
    assert "partner" not in synthesize(participant=3, seed=0, condition="plan").metadata
    assert "partner" not in synthesize(participant=3, seed=0, condition="plan", partner={}).metadata
    with pytest.raises(ValueError, match="patience.*reaction, watchfulness, tracking_noise"):
        synthesize(participant=3, seed=0, condition="plan", partner={"patience": 1.0})
    assert set(scenarios()["assembly"].partner) == {"reaction", "watchfulness", "tracking_noise"}


def test_the_jaco2_stands_at_the_station_corner_and_reaches_every_piece(log):
    from replay.studies.assembly.scenario import ROBOT_BASE

    xs = [v[0] for v in description()["objects"].values()]
    assert ROBOT_BASE[0] >= max(xs) and ROBOT_BASE[1] > 0.2  # beyond the row's end, behind it
    photos = {e.data["object"] for e in log.events if e.kind == "done" and e.data["by"] == "robot"}
    assert photos == {"WP1", "WP2", "WP3", "WP4"}
