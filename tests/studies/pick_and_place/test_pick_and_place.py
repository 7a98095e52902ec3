"""The pick-and-place study (issue #6): world and human model, closed and open loop, metrics."""

from __future__ import annotations

import numpy as np
import pytest

from replay.engine import run_closed_loop, run_open_loop
from replay.log import POSE_COLUMNS, Event, Log, Stream
from replay.metrics import metrics
from replay.pipelines import make_pipeline
from replay.run import Run, RunConfig
from replay.scenarios import scenarios
from replay.studies.pick_and_place.scenario import MAX_S, RATE_HZ, closed_loop_setup, synthesize

S = 1_000_000_000


@pytest.fixture(scope="module")
def log() -> Log:
    return synthesize(participant=2, trial=1, seed=0)


def test_synthesize_is_deterministic(log):
    again = synthesize(participant=2, trial=1, seed=0)
    assert again.streams.keys() == log.streams.keys()
    for name in log.streams:
        assert again[name] == log[name], name
    assert again.events == log.events and again.metadata == log.metadata
    other = synthesize(participant=3, trial=1, seed=0)
    assert not np.array_equal(other["hand/pose"].values[:50], log["hand/pose"].values[:50]) or (
        other.events != log.events
    )


def test_a_log_carries_the_streams_and_events_of_the_study(log):
    for name in (
        "hand/pose",
        "robot/ee_pose",
        "robot/joints",
        "robot/gripper",
        "objects/A/pose",
        "objects/B/pose",
        "objects/C/pose",
        "truth/human_target",
        "truth/robot_target",
    ):
        assert name in log, name
    kinds = [e.kind for e in log.events]
    assert kinds[0] == "trial_start" and kinds[-1] == "trial_end"
    grasps = [e for e in log.events if e.kind == "grasp"]
    places = [e for e in log.events if e.kind == "place"]
    assert sorted(e.data["object"] for e in places) == ["A", "B", "C"]
    assert {e.data["by"] for e in grasps} <= {"human", "robot"} and len(grasps) == 3
    # the joints put the end effector where the world says it is (IK on the Panda)
    from replay.kinematics import load_robot
    from replay.studies.pick_and_place.scenario import ROBOT_BASE

    q = log["robot/joints"].values[-1]
    ee = load_robot("panda").fk(q)[:3]
    world = np.array([ROBOT_BASE[0] - ee[0], -ee[1], ee[2]])
    assert np.linalg.norm(world - log["robot/ee_pose"].values[-1, :3]) < 0.01
    # the end effector moves no faster than a Panda's realistic speed
    ee = log["robot/ee_pose"]
    v = np.linalg.norm(np.diff(ee.values[:, :3], axis=0), axis=1) / (np.diff(ee.t_ns) / 1e9)
    assert v.max() <= 1.0 + 1e-9


def test_scenario_is_registered_with_its_closed_loop():
    scen = scenarios()["pick-and-place"]
    assert scen.rate_hz == RATE_HZ and scen.closed_loop is not None


@pytest.mark.parametrize("pipeline", ["dnf-anticipatory", "dnf-non-anticipatory"])
def test_closed_loop_finishes_the_task(log, pipeline):
    world, human, task = closed_loop_setup(dict(log.metadata), 0)
    run = run_closed_loop(world, human, make_pipeline(pipeline), task, RATE_HZ, 0, MAX_S, log.metadata)
    assert any(e.kind == "trial_end" for e in run.world.events)
    assert "debug/asl" in run.outputs and run.outputs["debug/asl"].values.shape[1] == 100


def test_open_loop_gives_the_fields_and_the_robots_target_over_time(log):
    run = run_open_loop(log, make_pipeline("dnf-anticipatory"), rate_hz=RATE_HZ)
    for f in ("aol", "orl", "asl", "ael"):
        assert run.outputs[f"debug/{f}"].values.shape[1] == 100
    target = run.outputs["command/target_id"].values[:, 0]
    assert (target >= 0).any()
    m = metrics()
    assert m["pp_intent_accuracy"](run) > 0.5
    assert m["pp_intent_lead_time"](run) > 0.0


def hand_made_run(hand_y: np.ndarray, ee_y: np.ndarray, human_t: np.ndarray, robot_t: np.ndarray) -> Run:
    t = np.arange(len(hand_y), dtype=np.int64) * (S // 10)

    def pose(y, x):
        v = np.zeros((len(t), 7))
        v[:, 0], v[:, 1], v[:, 6] = x, y, 1.0
        return v

    streams = [
        Stream("hand/pose", t, pose(hand_y, 0.0), POSE_COLUMNS),
        Stream("robot/ee_pose", t, pose(ee_y, 0.01), POSE_COLUMNS),
        Stream("truth/human_target", t, human_t.astype(float), ("index",)),
        Stream("truth/robot_target", t, robot_t.astype(float), ("index",)),
    ]
    world = Log.from_streams(streams, [Event(0, "trial_start", {}), Event(int(t[-1]), "trial_end", {})])
    return Run(RunConfig("x", 0, 10.0, "closed"), Log.from_streams([]), world)


def test_collisions_count_a_contested_grasp_once():
    n = 20
    hand = np.zeros(n)
    ee = np.full(n, 0.3)
    ee[3:6] = 0.0  # first contest over object 1: overlap on three ticks ...
    ee[8:10] = 0.0  # ... and again, still over object 1: the same contested grasp
    ee[14:16] = 0.02  # a second one, over object 2
    human = np.full(n, 1)
    human[12:] = 2
    robot = human.copy()
    robot[17:] = 0
    hand_made = hand_made_run(hand, ee, human, robot)
    assert metrics()["pp_collisions"](hand_made) == 2.0
    # overlapping while going for different objects is no collision
    assert metrics()["pp_collisions"](hand_made_run(hand, ee, human, (human + 1) % 3)) == 0.0
    # going for the same object without touching is none either
    assert metrics()["pp_collisions"](hand_made_run(hand, np.full(n, 0.3), human, human)) == 0.0


def with_phase(run: Run, phase: np.ndarray) -> Run:
    t = run.world["hand/pose"].t_ns
    world = Log.from_streams(
        [*run.world.streams.values(), Stream("truth/human_phase", t, phase.astype(float), ("index",))],
        run.world.events,
    )
    return Run(run.config, run.outputs, world)


def test_idle_time_counts_from_the_trial_start():
    run = hand_made_run(np.zeros(20), np.zeros(20), np.zeros(20), np.zeros(20))
    phase = np.array([0, 0, 1, 1, 0, 0, 0, 3, 3, 4, 0, 0, 1, 1, 1, 1, 1, 1, 1, 1])
    r = with_phase(run, phase)
    # 7 ticks of 0.1 s, the 2 before the first move included (the study's definition)
    assert metrics()["pp_idle_time_human"](r) == pytest.approx(0.7)
    assert np.isnan(metrics()["pp_idle_time_robot"](r))


def test_spheres_of_5_cm_radius_collide_when_their_centres_are_closer_than_10_cm():
    n = 10
    same = np.full(n, 1)
    # hand at y = 0, the end effector 1 cm off in x and `gap` in y: centres 9.1, 6.1, 11 cm apart
    for gap, hit in ((0.09, 1.0), (0.06, 1.0), (0.11, 0.0)):
        ee = np.full(n, 0.5)
        ee[4:6] = gap
        assert metrics()["pp_collisions"](hand_made_run(np.zeros(n), ee, same, same)) == hit


def test_collisions_split_by_the_persons_phase_and_sum_to_the_total():
    n = 30
    hand, ee = np.zeros(n), np.full(n, 0.5)
    human = np.full(n, 0)
    human[10:20], human[20:] = 1, 2
    robot = human.copy()
    ee[2:4] = 0.0  # object 0: first overlap while reaching ...
    ee[6:8] = 0.0  # ... and again while grasping: still the one collision, counted where it began
    ee[12:14] = 0.0  # object 1: first overlap while the person grasps it
    ee[24:26] = 0.0  # object 2: first overlap while the person carries it away
    phase = np.zeros(n, dtype=int)
    phase[1:5], phase[5:10] = 1, 2  # reach, grasp (object 0)
    phase[10:12], phase[12:15], phase[15:20] = 1, 2, 3  # reach, grasp, carry (object 1)
    phase[20:24], phase[24:] = 1, 5  # reach, return (object 2)
    r = with_phase(hand_made_run(hand, ee, human, robot), phase)
    m = metrics()
    split = {k: m[f"pp_collisions_{k}"](r) for k in ("reaching", "grasped", "returning")}
    assert split == {"reaching": 1.0, "grasped": 1.0, "returning": 1.0}
    assert sum(split.values()) == m["pp_collisions"](r) == 3.0
    # without the person's phases the split is unknown, the total is not
    bare = hand_made_run(hand, ee, human, robot)
    assert np.isnan(m["pp_collisions_reaching"](bare)) and m["pp_collisions"](bare) == 3.0


def test_the_phase_split_sums_to_the_collisions_in_closed_loop():
    m = metrics()
    seen = 0.0
    for p in (1, 2, 3):
        log = synthesize(participant=p, trial=1, seed=0, ik=False)
        meta = dict(log.metadata, closed_loop_pipeline="dnf-non-anticipatory")
        world, human, task = closed_loop_setup(meta, 0)
        world.ik = False
        run = run_closed_loop(
            world, human, make_pipeline("dnf-non-anticipatory"), task, RATE_HZ, 0, MAX_S, meta
        )
        parts = [m[f"pp_collisions_{k}"](run) for k in ("reaching", "grasped", "returning")]
        assert sum(parts) == m["pp_collisions"](run)
        seen += m["pp_collisions"](run)
    assert seen > 0  # the check saw collisions


def test_rerun_view_has_the_four_fields_over_time_and_the_events(log, tmp_path):
    from rerun.chunk import RrdReader

    from replay.viz import blueprint_for, run_to_rrd

    run = run_open_loop(log, make_pipeline("dnf-non-anticipatory"), rate_hz=RATE_HZ)
    path = run_to_rrd(run, tmp_path / "pp.rrd")
    rows: dict[str, int] = {}
    static: set[str] = set()
    for chunk in RrdReader(path).stream():
        if chunk.is_static:
            static.add(str(chunk.entity_path))
        else:
            rows[str(chunk.entity_path)] = rows.get(str(chunk.entity_path), 0) + chunk.num_rows
    n_ticks = len(run.outputs["debug/ael"])
    for f in ("aol", "orl", "asl", "ael"):
        assert rows.get(f"/fields/{f}/u") == n_ticks
        assert f"/fields/{f}/threshold" in static
    assert rows.get("/pick_and_place/events", 0) >= 6  # 3 grasps, 3 places, targets...
    assert {"/world/container", "/world/table", "/world/hand/pose/sphere"} <= static
    from replay.studies.pick_and_place.viz import views

    names = [v.name for v in views(log, run)]
    assert "AEL (robot target)" in names and len(names) == 5
    blueprint_for(log, run)  # builds with them


def test_the_preset_end_to_end_shrunk(tmp_path):
    import json

    from replay.study import get_study
    from replay.study_run import run_study

    preset = get_study("pick-and-place")
    assert (preset.participants, preset.trials, preset.order) == (10, 20, "")
    md, _ = run_study("pick-and-place", tmp_path, participants=3, trials=1, progress=False)
    text = md.read_text()
    assert "## Idle time: linear mixed model (agent x condition)" in text
    assert "## Published findings: reproduced here?" in text
    checked = json.loads((tmp_path / "findings.json").read_text())
    assert {f["metric"] for f in checked} >= {"pp_collisions", "task_completion_time", "pp_idle_time_robot"}
    design = json.loads((tmp_path / "design.json").read_text())
    assert design["mode"] == "closed" and design["pipelines"] == preset.pipeline_names()
    assert design["unit"] == "trial"  # paired tests on the trials, as the study's V values imply
    # counterbalanced by parity: odd participants met anticipation first
    from replay.readers import open_log

    orders = {
        open_log(p).metadata["participant"]: open_log(p).metadata["condition_order"][0]
        for p in sorted((tmp_path / "logs").iterdir())
    }
    assert orders == {1: "dnf-anticipatory", 2: "dnf-non-anticipatory", 3: "dnf-anticipatory"}


def test_significance_findings_are_checked():
    from replay.report.findings import check

    summary = {"metrics": {"m": {"test": {"stars": "n.s.", "report": "t(9) = 0.1, p = .9"}}}}
    assert check({"claim": "c", "metric": "m", "significant": False}, summary)["result"] == "reproduced"
    assert check({"claim": "c", "metric": "m", "significant": True}, summary)["result"] == "not reproduced"
    assert check({"claim": "c", "metric": "x", "significant": True}, summary)["result"] == "not checked"


def test_bench_section_runs_small():
    from replay.studies.pick_and_place.bench import pick_and_place_benchmark, summary_lines

    r = pick_and_place_benchmark(seconds=0.4, trials=3, repeats=1, progress=False)
    assert r["steps"] == 20 and r["single_x_realtime"] > 0 and r["batch_vs_single_throughput"] > 0
    assert "x100" in "\n".join(summary_lines(r))


def test_mixed_model_of_idle_time_recovers_a_known_agent_effect():
    import pandas as pd

    from replay.report.mixed import fit, long_table

    rng = np.random.default_rng(0)
    rows = []
    for p in range(1, 9):
        offset = rng.normal(0, 0.2)
        for trial in range(1, 6):
            for pipe in ("dnf-anticipatory", "dnf-non-anticipatory"):
                for agent, effect in (("human", 0.0), ("robot", 1.0)):
                    value = 2.0 + effect + offset + rng.normal(0, 0.1)
                    rows.append(
                        {
                            "metric": f"pp_idle_time_{agent}",
                            "pipeline": pipe,
                            "participant": p,
                            "trial": trial,
                            "value": value,
                        }
                    )
    df = pd.DataFrame(rows)
    spec = {"metrics": {"human": "pp_idle_time_human", "robot": "pp_idle_time_robot"}, "factor": "agent"}
    assert len(long_table(df, spec)) == len(df)
    res = fit(df, spec)
    agent = next(f for f in res.fixed if f.term == "C(agent)[T.robot]")
    assert agent.estimate == pytest.approx(1.0, abs=0.1) and agent.p < 0.001
    cond = next(f for f in res.fixed if f.term == "C(condition)[T.dnf-non-anticipatory]")
    assert cond.p > 0.01
    assert res.re_formula == "~C(condition) + C(agent)"


def test_anticipation_means_fewer_collisions_during_the_reach_in_closed_loop():
    """The study credits its collision result to prediction during the person's reach: counted
    there, over 20 trials (10 participants x 2), the anticipatory robot collides less often."""
    collisions = {"dnf-anticipatory": 0.0, "dnf-non-anticipatory": 0.0}
    for p in range(1, 11):
        for trial in (1, 2):
            log = synthesize(participant=p, trial=trial, seed=0, ik=False)
            for name in collisions:
                meta = dict(log.metadata, closed_loop_pipeline=name)
                world, human, task = closed_loop_setup(meta, 0)
                world.ik = False
                run = run_closed_loop(world, human, make_pipeline(name), task, RATE_HZ, 0, MAX_S, meta)
                collisions[name] += metrics()["pp_collisions_reaching"](run)
    assert collisions["dnf-anticipatory"] < collisions["dnf-non-anticipatory"]
