"""The replay engine: zero-order hold, vectorised == step-by-step, determinism, closed loop."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from replay.cli import app
from replay.engine import observe_block, run_closed_loop, run_open_loop
from replay.log import POSE_COLUMNS, Log, Stream
from replay.pipelines import Command, Intent, Pipeline, make_pipeline, pipelines
from replay.readers.writers import write_mcap
from replay.run import load_run, save_run
from replay.studies.reaching.demo import outcome
from replay.studies.reaching.scenario import (
    DEFAULT_OBJECTS,
    ROBOT_HOME,
    ReachingHuman,
    ReachingWorld,
    synthesize,
)

SCENARIO = {"objects": {k: list(v) for k, v in DEFAULT_OBJECTS.items()}, "robot_home": list(ROBOT_HOME)}


class Spy:
    """Intent model and controller that record what they were shown."""

    def __init__(self):
        self.seen = []

    def reset(self, ctx):
        self.seen = []
        self.rng_draw = ctx.rng.random()

    def update(self, t_ns, obs):
        self.seen.append((t_ns, {k: v.copy() for k, v in obs.values.items()}, dict(obs.stamp_ns)))
        return Intent()

    def command(self, t_ns, obs, intent):
        return Command()


def two_stream_log():
    a = Stream("a", [10, 20, 30, 30], [[1.0], [2.0], [3.0], [4.0]], ("v",))
    b = Stream("b", [25, 50], [[10.0], [20.0]], ("v",))
    return Log.from_streams([a, b], metadata={"scenario_description": {"objects": {}}})


def test_zero_order_hold_and_ties():
    spy = Spy()
    pipe = Pipeline("spy", spy, spy, ("a", "b"))
    run_open_loop(two_stream_log(), pipe, rate_hz=1e8, seed=0)  # a tick every 10 ns
    got = {t: ({k: float(v[0]) for k, v in vals.items()}, stamps) for t, vals, stamps in spy.seen}
    assert sorted(got) == [10, 20, 30, 40, 50]
    assert got[10] == ({"a": 1.0}, {"a": 10})  # b has not started yet
    assert got[20][0] == {"a": 2.0}
    # b's sample at 25 is held at 30; a's two samples stamped 30: the one recorded last wins
    assert got[30] == ({"a": 4.0, "b": 10.0}, {"a": 30, "b": 25})
    assert got[50][0] == {"a": 4.0, "b": 20.0}  # a sample stamped at the tick is visible at it


def test_observe_block_matches_step_observations():
    log = two_stream_log()
    block = observe_block(log, ("b", "a"), np.array([5, 25, 35]))
    assert list(block.values) == ["a", "b"]  # sorted name order
    np.testing.assert_array_equal(block.values["b"][:, 0], [np.nan, 10.0, 10.0])
    np.testing.assert_array_equal(block.stamp_ns["a"], [-1, 20, 30])


@pytest.mark.parametrize("name", ["nearest-goal", "complementary-goal"])
@pytest.mark.parametrize(("participant", "trial", "rate"), [(1, 1, 100.0), (2, 3, 250.0), (3, 2, 60.0)])
def test_vectorised_path_equals_step_path(name, participant, trial, rate):
    log = synthesize(participant, trial, seed=5)
    fast = run_open_loop(log, make_pipeline(name), rate_hz=rate, seed=1, vectorised=True)
    slow = run_open_loop(log, make_pipeline(name), rate_hz=rate, seed=1, vectorised=False)
    assert fast.outputs == slow.outputs
    assert len(fast.outputs["intent/probs"]) > 50


def test_robot_pose_in_the_log_is_used(tmp_path):
    log = synthesize(1, 1, seed=0)
    hand = log["hand/pose"]
    ee = Stream(
        "robot/ee_pose", hand.t_ns, np.tile([0.2, 0.1, 0.1, 0, 0, 0, 1.0], (len(hand), 1)), POSE_COLUMNS
    )
    with_robot = log.replace(streams={**log.streams, "robot/ee_pose": ee})
    a = run_open_loop(with_robot, make_pipeline("complementary-goal"), vectorised=True)
    b = run_open_loop(with_robot, make_pipeline("complementary-goal"), vectorised=False)
    c = run_open_loop(log, make_pipeline("complementary-goal"))
    assert a.outputs == b.outputs
    assert a.outputs["command/twist"] != c.outputs["command/twist"]


def test_same_inputs_and_seed_give_identical_bytes(tmp_path):
    log_path = tmp_path / "trial.mcap"
    write_mcap(synthesize(2, 1, seed=3), log_path)
    for out in ("a", "b"):
        res = CliRunner().invoke(
            app,
            ["run", str(log_path), "-p", "complementary-goal", "--out", str(tmp_path / out), "--seed", "4"],
        )
        assert res.exit_code == 0, res.output
    for name in ("outputs.parquet", "manifest.json"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    manifest = json.loads((tmp_path / "a" / "manifest.json").read_text())
    assert manifest["inputs"]["trial.mcap"] == hashlib.sha256(log_path.read_bytes()).hexdigest()
    assert (
        manifest["outputs"]["outputs.parquet"]
        == hashlib.sha256((tmp_path / "a" / "outputs.parquet").read_bytes()).hexdigest()
    )
    assert manifest["config"]["seed"] == 4 and manifest["config"]["pipeline"] == "complementary-goal"
    back = load_run(tmp_path / "a")
    assert back.outputs["intent/probs"].columns == ("A", "B", "C")


def test_nearest_goal_finds_the_target_and_complementary_avoids_it():
    # participants 1..3, trials without a change of mind: the prediction settles on the target
    rows = []
    for p in (1, 2, 3):
        for t in (1, 2, 3, 4):
            log = synthesize(p, t, seed=0)
            if any(e.kind == "change_of_mind" for e in log.events):
                continue
            for name in ("nearest-goal", "complementary-goal"):
                rows.append(outcome(run_open_loop(log, make_pipeline(name))))
    near = [r for r in rows if r["pipeline"] == "nearest-goal"]
    comp = [r for r in rows if r["pipeline"] == "complementary-goal"]
    assert len(near) >= 4
    assert np.mean([r["goal_accuracy"] for r in near]) > 0.75
    assert np.mean([r["conflict_fraction"] for r in near]) > 0.75
    assert np.mean([r["conflict_fraction"] for r in comp]) < 0.2


def test_complementary_target_is_never_the_predicted_goal():
    run = run_open_loop(synthesize(3, 1, seed=2), make_pipeline("complementary-goal"))
    goal = run.outputs["intent/goal"].values[:, 0]
    target = run.outputs["command/target_id"].values[:, 0]
    both = (goal >= 0) & (target >= 0)
    assert both.any() and not np.any(goal[both] == target[both])


def test_intent_change_events_mark_every_change():
    run = run_open_loop(synthesize(2, 3, seed=5), make_pipeline("nearest-goal"))
    goal = run.outputs["intent/goal"].values[:, 0]
    changes = [e for e in run.outputs.events if e.kind == "intent_change"]
    assert len(changes) == 1 + int(np.count_nonzero(np.diff(goal)))


def test_registry_errors_name_what_is_known():
    assert {"nearest-goal", "complementary-goal"} <= set(pipelines())
    with pytest.raises(ValueError, match="known: .*nearest-goal"):
        make_pipeline("nope")
    with pytest.raises(ValueError, match="no parameter 'gian'"):
        make_pipeline("nearest-goal", gian=1.0)


def test_log_without_the_inputs_is_a_clear_error():
    log = two_stream_log()
    with pytest.raises(ValueError, match="none of the streams the pipeline reads: hand/pose"):
        run_open_loop(log, make_pipeline("nearest-goal"))


def closed(name, seed, noise=0.0, participant=2):
    return run_closed_loop(
        ReachingWorld(noise_m=noise),
        ReachingHuman(participant, seed=0),
        make_pipeline(name),
        SCENARIO,
        rate_hz=100.0,
        seed=seed,
        max_s=10.0,
        metadata={"log_id": "c"},
    )


def test_closed_loop_is_reproducible_and_seeded(tmp_path):
    a, b, c = (
        closed("nearest-goal", 1, 0.001),
        closed("nearest-goal", 1, 0.001),
        closed("nearest-goal", 2, 0.001),
    )
    assert a.outputs == b.outputs and a.world == b.world
    assert a.world != c.world  # sensor noise comes from the run's seed
    save_run(a, tmp_path / "a")
    save_run(b, tmp_path / "b")
    assert (tmp_path / "a" / "world.parquet").read_bytes() == (tmp_path / "b" / "world.parquet").read_bytes()


def test_closed_loop_robot_moves_by_its_commands():
    run = closed("complementary-goal", 0)
    ee = run.world["robot/ee_pose"].values[:, :3]
    twist = run.outputs["command/twist"].values[:, :3]
    np.testing.assert_allclose(ee[1:] - ee[:-1], twist[:-1] * 0.01, atol=1e-12)
    assert np.linalg.norm(ee[-1] - ee[0]) > 0.05


def test_closed_loop_human_takes_an_object_and_the_run_ends():
    run = closed("complementary-goal", 0)
    taken = [e for e in run.world.events if e.kind == "taken"]
    assert any(e.data["by"] == "human" for e in taken)
    assert run.world["hand/pose"].t_ns[-1] - run.world["hand/pose"].t_ns[0] < 10e9
