"""Rerun recordings: written with ``replay.viz``, read back with rerun's own chunk reader."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
import rerun.blueprint as rrb
from rerun.chunk import RrdReader

from replay.log import POSE_COLUMNS, WRENCH_COLUMNS, Log, Stream
from replay.run import Run, RunConfig
from replay.testing.synthetic import comanipulation_like
from replay.viz import FORCE_SCALE, TIMELINE, blueprint_for, log_to_rrd, run_to_rrd

ROW_ID = "rerun.controls.RowId"


def read(path: Path) -> dict[str, pa.Table]:
    """The temporal rows of each entity of the recording, sorted by ``log_time``."""
    parts: dict[str, list[pa.Table]] = defaultdict(list)
    for chunk in RrdReader(path).stream():
        if not chunk.is_static:
            assert chunk.timeline_names == [TIMELINE]
            parts[chunk.entity_path].append(pa.Table.from_batches([chunk.to_record_batch()]))
    out = {}
    for entity, tables in parts.items():
        table = pa.concat_tables(tables, promote_options="default")
        out[entity] = table.sort_by(TIMELINE)
    return out


def static(path: Path) -> dict[str, dict[str, list]]:
    """The static components of each entity: entity -> component -> values."""
    out: dict[str, dict[str, list]] = defaultdict(dict)
    for chunk in RrdReader(path).stream():
        if chunk.is_static:
            batch = chunk.to_record_batch()
            out[chunk.entity_path].update(
                {n: batch[n].to_pylist() for n in batch.schema.names if n != ROW_ID}
            )
    return out


def times(table: pa.Table) -> np.ndarray:
    return table[TIMELINE].cast(pa.int64()).to_numpy()


def flat(table: pa.Table, column: str) -> np.ndarray:
    """One value (or one fixed-size vector) per row of a list column, as an array."""
    return np.array([row[0] for row in table[column].to_pylist()], dtype=np.float64)


@pytest.fixture(scope="module")
def log() -> Log:
    return comanipulation_like(1.0)


@pytest.fixture(scope="module")
def rrd(log: Log, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return log_to_rrd(log, tmp_path_factory.mktemp("viz") / "log.rrd")


@pytest.fixture(scope="module")
def run(log: Log) -> Run:
    t = log["object/pose"].t_ns
    n = len(t)
    probs = np.stack([np.linspace(0.2, 0.9, n), np.linspace(0.8, 0.1, n)], axis=1)
    target = np.full((n, 3), np.nan)
    target[n // 2 :] = [0.5, 0.1, 0.2]
    out = Log.from_streams(
        [
            Stream("intent/probs", t, probs, ("a", "b")),
            Stream("command/target", t, target, ("x", "y", "z")),
            Stream("command/twist", t, np.full((n, 6), 0.1), ("vx", "vy", "vz", "wx", "wy", "wz")),
            Stream(
                "debug/field",
                t,
                np.random.default_rng(0).random((n, 20)),
                tuple(f"u[{i}]" for i in range(20)),
            ),
        ]
    )
    return Run(RunConfig("x", 0, 100.0), outputs=out, world=log)


def test_entities_and_row_counts(log: Log, rrd: Path) -> None:
    data = read(rrd)
    assert len(data["/world/object/pose"]) == len(log["object/pose"]) == 100
    for name in ("human/wrench", "robot/wrench"):
        assert len(data[f"/world/{name}"]) == len(log[name]) == 1000  # force arrows
        for col in WRENCH_COLUMNS:
            assert len(data[f"/plots/{name}/{col}"]) == 1000
    # poses are transforms, not series
    assert not any(e.startswith("/plots/object") for e in data)
    assert {"Transform3D:translation", "Transform3D:quaternion"} <= set(
        data["/world/object/pose"].column_names
    )
    assert "TransformAxes3D:axis_length" in static(rrd)["/world/object/pose"]


def test_scalar_series_equal_the_stream(log: Log, rrd: Path) -> None:
    table = read(rrd)["/plots/human/wrench/fy"]
    s = log["human/wrench"]
    np.testing.assert_array_equal(times(table), s.t_ns)  # ns stamps carried exactly
    np.testing.assert_array_equal(flat(table, "Scalars:scalars"), s.column("fy"))
    assert static(rrd)["/plots/human/wrench/fy"]["SeriesLines:names"] == [["fy [N]"]]


def test_pose_transforms_equal_the_stream(log: Log, rrd: Path) -> None:
    table = read(rrd)["/world/object/pose"]
    s = log["object/pose"]
    np.testing.assert_array_equal(times(table), s.t_ns)
    np.testing.assert_allclose(flat(table, "Transform3D:translation"), s.values[:, :3], atol=1e-6)
    np.testing.assert_allclose(flat(table, "Transform3D:quaternion"), s.values[:, 3:], atol=1e-6)


def test_events_and_labels(log: Log, rrd: Path) -> None:
    data = read(rrd)
    texts = [row[0] for row in data["/events"]["TextLog:text"].to_pylist()]
    assert len(texts) == len(log.events) == 2
    assert texts[0] == 'trial_start {"target": "A"}' and texts[1] == "trial_end"
    np.testing.assert_array_equal(times(data["/events"]), [e.t_ns for e in log.events])
    labels = [row[0] for row in data["/labels/synthetic"]["TextLog:text"].to_pylist()]
    assert len(labels) == 2 * len(log.segments)
    assert labels[0] == "WH start" and labels[-1] == "WH end"
    # the active label as a step: CD=0, WH=1, -1 after the last segment ends
    active = data["/labels/synthetic/active"]
    v, t = flat(active, "Scalars:scalars"), times(active)
    seg = log.segments
    assert v[0] == 1 and v[-1] == -1
    assert v[np.searchsorted(t, seg[1].start_ns)] == 0 and v[np.searchsorted(t, seg[1].start_ns) - 1] == 1


def test_wrench_arrows_start_at_the_pose_of_application(tmp_path: Path) -> None:
    ms = 1_000_000
    force = np.array([[10.0, 0, 0, 0, 0, 0], [0, 20.0, 0, 0, 0, 0], [0, 0, 30.0, 0, 0, 0]])
    hand = np.array([[1.0, 2.0, 3.0, 0, 0, 0, 1], [4.0, 5.0, 6.0, 0, 0, 0, 1]])
    obj = np.array([[7.0, 8.0, 9.0, 0, 0, 0, 1]])
    log = Log.from_streams(
        [
            Stream("human/wrench", [0, 10 * ms, 20 * ms], force, WRENCH_COLUMNS),
            Stream("robot/wrench", [0, 10 * ms, 20 * ms], force, WRENCH_COLUMNS),
            Stream("hand/pose", [0, 15 * ms], hand, POSE_COLUMNS),
            Stream("object/pose", [5 * ms], obj, POSE_COLUMNS),
            Stream("sensor/temp", [0, 1], [[20.0], [21.0]], ("celsius",), ("degC",)),
        ]
    )
    data = read(log_to_rrd(log, tmp_path / "w.rrd"))
    human = data["/world/human/wrench"]
    # zero-order hold of hand/pose at the wrench stamps
    np.testing.assert_allclose(flat(human, "Arrows3D:origins"), hand[[0, 0, 1], :3])
    np.testing.assert_allclose(flat(human, "Arrows3D:vectors"), force[:, :3] * FORCE_SCALE, rtol=1e-6)
    # no robot/ee_pose: the object's (its first sample before it starts)
    np.testing.assert_allclose(flat(data["/world/robot/wrench"], "Arrows3D:origins"), obj[[0, 0, 0], :3])
    # any other stream is a series per column
    np.testing.assert_array_equal(flat(data["/plots/sensor/temp/celsius"], "Scalars:scalars"), [20.0, 21.0])

    lone = Log.from_streams([Stream("human/wrench", [0, 1], force[:2], WRENCH_COLUMNS)])
    data = read(log_to_rrd(lone, tmp_path / "lone.rrd"))
    np.testing.assert_array_equal(flat(data["/world/human/wrench"], "Arrows3D:origins"), np.zeros((2, 3)))


def test_same_log_same_recording(log: Log, rrd: Path, tmp_path: Path) -> None:
    again = log_to_rrd(log, tmp_path / "again.rrd")
    (a,), (b,) = RrdReader(rrd).recordings(), RrdReader(again).recordings()
    assert a.recording_id == b.recording_id == "synthetic" and a.application_id == "hrc-replay"
    first, second = read(rrd), read(again)
    assert first.keys() == second.keys()
    for entity in first:
        assert first[entity].drop([ROW_ID]).equals(second[entity].drop([ROW_ID])), entity
    assert static(rrd) == static(again)
    assert log_to_rrd(log, tmp_path / "named.rrd", recording_id="mine")
    assert RrdReader(tmp_path / "named.rrd").recordings()[0].recording_id == "mine"


def test_run_outputs(run: Run, tmp_path: Path) -> None:
    path = run_to_rrd(run, tmp_path / "run.rrd")
    assert RrdReader(path).recordings()[0].recording_id == "synthetic-x-0"
    data = read(path)
    probs = run.outputs["intent/probs"]
    for j, goal in enumerate(("a", "b")):
        table = data[f"/run/intent/{goal}"]
        np.testing.assert_array_equal(times(table), probs.t_ns)
        np.testing.assert_array_equal(flat(table, "Scalars:scalars"), probs.values[:, j])
    # the world is there too
    assert len(data["/plots/human/wrench/fx"]) == 1000
    # the target: no point while NaN, one point after
    target = data["/world/run/target"]["Points3D:positions"].to_pylist()
    n = len(probs)
    assert len(target) == n and all(row == [] for row in target[: n // 2])
    np.testing.assert_allclose(target[-1][0], [0.5, 0.1, 0.2], rtol=1e-6)
    assert len(data["/world/run/twist"]) == n
    assert len(data["/run/plots/command/twist/vx"]) == n
    # a wide debug stream is one tensor per tick, not 20 series
    assert len(data["/run/debug/field"]) == n and "Tensor:data" in data["/run/debug/field"].column_names
    assert not any(e.startswith("/run/plots/debug") for e in data)


def _views(container) -> list:
    out = []
    for part in container.contents:
        out += _views(part) if hasattr(part, "contents") and not hasattr(part, "class_identifier") else [part]
    return out


def test_blueprint(log: Log, run: Run, rrd: Path) -> None:
    bp = blueprint_for(log, run)
    assert isinstance(bp, rrb.Blueprint)
    views = {(v.class_identifier, str(v.origin)) for v in _views(bp.root_container)}
    assert {
        ("3D", "/world"),
        ("TimeSeries", "/plots/human/wrench"),
        ("TimeSeries", "/plots/robot/wrench"),
        ("TimeSeries", "/run/intent"),
        ("TextLog", "/"),
    } <= views
    assert ("TimeSeries", "/run/intent") not in {
        (v.class_identifier, str(v.origin)) for v in _views(blueprint_for(log).root_container)
    }
    # the recording carries it as its default blueprint
    reader = RrdReader(rrd)
    (store,) = reader.blueprints()
    kinds, origins = set(), set()
    for chunk in reader.stream(store=store):
        batch = chunk.to_record_batch()
        if "ViewBlueprint:class_identifier" in batch.schema.names:
            kinds.update(r[0] for r in batch["ViewBlueprint:class_identifier"].to_pylist())
            origins.update(r[0] for r in batch["ViewBlueprint:space_origin"].to_pylist())
    assert {"3D", "TimeSeries", "TextLog"} <= kinds
    assert {"/world", "/plots/human/wrench", "/plots/robot/wrench"} <= origins


def test_robot_model_moves(tmp_path: Path) -> None:
    kinematics = pytest.importorskip("replay.kinematics")
    panda = kinematics.load_robot("panda")
    q = np.stack([panda.q_neutral + d for d in (0.0, 0.1, 0.2)])
    t = np.array([0, 10_000_000, 20_000_000])
    joints = Stream("robot/joints", t, q, panda.joint_names, ("rad",) * len(panda.joint_names))
    wrench = Stream("robot/wrench", t, np.ones((3, 6)), WRENCH_COLUMNS)
    log = Log.from_streams([joints, wrench], metadata={"log_id": "arm", "robot": "panda"})
    data = read(log_to_rrd(log, tmp_path / "arm.rrd"))
    ee = data["/world/robot/ee"]
    np.testing.assert_allclose(flat(ee, "Transform3D:translation"), panda.fk(q)[:, :3], atol=1e-6)
    assert len(data[f"/plots/robot/joints/{panda.joint_names[0]}"]) == 3
    # the robot's wrench is applied at the end effector
    np.testing.assert_allclose(
        flat(data["/world/robot/wrench"], "Arrows3D:origins"), panda.fk(q)[:, :3], atol=1e-6
    )
    # without a robot named, no FK
    plain = read(log_to_rrd(log.replace(metadata={"log_id": "arm"}), tmp_path / "plain.rrd"))
    assert "/world/robot/ee" not in plain


def test_comanipulation_run_shows_box_goal_colours_and_patterns(tmp_path: Path) -> None:
    from replay.engine import run_open_loop
    from replay.pipelines import make_pipeline
    from replay.studies.comanipulation.scenario import synthesize

    log = synthesize(1, 9, seed=0)  # Tr-S9: a conflict, so the patterns change
    run = run_open_loop(log, make_pipeline("comanip-rb"), rate_hz=125.0)
    path = run_to_rrd(Run(run.config, run.outputs, log), tmp_path / "c.rrd")
    data, fixed = read(path), static(path)
    np.testing.assert_allclose(
        fixed["/world/object/pose/box"]["Boxes3D:half_sizes"][0][0], [0.15, 0.125, 0.05]
    )
    assert fixed["/world/human/wrench"]["Arrows3D:colors"] and fixed["/world/robot/wrench"]["Arrows3D:colors"]
    human, robot = (fixed[f"/world/{n}/wrench"]["Arrows3D:colors"][0][0] for n in ("human", "robot"))
    assert human != robot  # blue and red, as packed RGBA
    truth = [row[0] for row in data["/patterns/true"]["TextLog:text"].to_pylist()]
    segs = [s.label for s in sorted(log.segments, key=lambda s: s.start_ns)]
    assert truth[0] == "-" and [t for t in truth if t != "-"] == segs  # one row per change
    predicted = data["/patterns/predicted"]["TextLog:text"].to_pylist()
    assert {row[0] for row in predicted} <= {"WH", "CD", "CP", "-"} and len(predicted) >= 1
    goal = data["/world/run/goal"]
    target = run.outputs["command/target"].values
    centers = [row for row in goal["Boxes3D:centers"].to_pylist() if row]
    np.testing.assert_allclose(centers[0][0], target[np.isfinite(target).all(axis=1)][0], rtol=1e-6)
