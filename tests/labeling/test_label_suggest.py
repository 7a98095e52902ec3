"""Suggested labels: from ground truth, a run's index stream and change points; accepting them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from replay.cli import app
from replay.labeling import LabelDoc, LabelStore
from replay.labeling.suggest import (
    accept,
    add_suggestions,
    flags,
    from_changepoints,
    from_index_stream,
    from_log_segments,
)
from replay.log import WRENCH_COLUMNS, Log, Segment, Stream
from replay.readers.writers import write_mcap
from replay.run import Run, RunConfig, save_run

runner = CliRunner()
T0 = 1_767_225_600_000_000_000
MS = 1_000_000


def pattern_stream(values: list[float], period_ns: int = 8 * MS) -> Stream:
    t = T0 + np.arange(len(values), dtype=np.int64) * period_ns
    return Stream("debug/pattern", t, np.array(values, dtype=float), ("pattern[0]",))


def test_index_stream_gives_runs_of_equal_index():
    s = pattern_stream([0, 0, 1, 1, 1, -1, np.nan, 2, 2, 0])
    segs = from_index_stream(s, ["WH", "CD", "CP"], annotator="ann")
    assert segs == [
        Segment(T0, T0 + 16 * MS, "WH", "ann"),
        Segment(T0 + 16 * MS, T0 + 40 * MS, "CD", "ann"),
        # -1 and NaN are "no pattern": a gap
        Segment(T0 + 56 * MS, T0 + 72 * MS, "CP", "ann"),
        # the last run lasts one tick period
        Segment(T0 + 72 * MS, T0 + 80 * MS, "WH", "ann"),
    ]


def test_short_runs_are_dropped_and_the_end_is_clipped():
    s = pattern_stream([0, 0, 0, 1, 0, 0, 2, 2, 2])
    segs = from_index_stream(s, ["WH", "CD", "CP"], min_s=0.016, end_ns=T0 + 70 * MS)
    assert [(x.start_ns - T0, x.end_ns - T0, x.label) for x in segs] == [
        (0, 24 * MS, "WH"),
        # the one-tick CD (8 ms) is dropped, not merged: its gap stays
        (32 * MS, 48 * MS, "WH"),
        (48 * MS, 70 * MS, "CP"),
    ]


def test_an_index_outside_the_classes_names_stream_and_sample():
    s = pattern_stream([0, 1, 3])
    with pytest.raises(ValueError, match=r"debug/pattern.*sample 2.*3\.0"):
        from_index_stream(s, ["WH", "CD", "CP"])
    with pytest.raises(ValueError, match="sample 1"):
        from_index_stream(pattern_stream([0, 0.5]), ["WH", "CD"])


def test_ground_truth_is_selected_by_annotator():
    log = Log.from_streams(
        [pattern_stream([0] * 10)],
        segments=[
            Segment(T0 + 10, T0 + 20, "CD", "alice"),
            Segment(T0, T0 + 10, "WH", "ground-truth", 0.9, "scripted"),
        ],
    )
    assert from_log_segments(log, "ground-truth", "bob") == [
        Segment(T0, T0 + 10, "WH", "bob", 0.9, "scripted")
    ]
    assert [s.label for s in from_log_segments(log, "*", "bob")] == ["WH", "CD"]
    with pytest.raises(ValueError, match="no segments by 'carol'.*alice, ground-truth"):
        from_log_segments(log, "carol")


def test_new_suggestions_replace_old_ones_and_keep_clear_of_accepted_segments():
    doc = LabelDoc(
        "L",
        "bob",
        (Segment(0, 10, "WH", "bob"), Segment(10, 30, "CD", "bob"), Segment(40, 50, "CP", "bob")),
        version=4,
        suggested=(True, False, True),
    )
    new = add_suggestions(doc, [Segment(0, 60, "CP", "x")], "comanipulation")
    # the accepted CD stays; the old suggestions go; the new one is cut around the CD
    assert new.segments == (
        Segment(0, 10, "CP", "bob"),
        Segment(10, 30, "CD", "bob"),
        Segment(30, 60, "CP", "bob"),
    )
    assert new.suggested == (True, False, True)
    assert new.label_set == "comanipulation" and new.version == 4


def test_accept_clears_flags_and_refuses_what_is_not_a_suggestion():
    segs = [Segment(0, 1, "WH"), Segment(1, 2, "CD"), Segment(2, 3, "CP")]
    doc = add_suggestions(LabelDoc("L", "bob", version=1), segs)
    assert doc.suggested == (True, True, True)
    assert flags(accept(doc, [1])) == (True, False, True)
    assert flags(accept(doc)) == (False, False, False)
    with pytest.raises(ValueError, match="no segment 3"):
        accept(doc, [3])
    with pytest.raises(ValueError, match="segment 1 is not a suggestion"):
        accept(accept(doc, [1]), [1])
    # a file from before suggestions existed has no flags: nothing is a suggestion
    assert flags(LabelDoc("L", "bob", (Segment(0, 1, "WH"),))) == (False,)


def step_log(duration_s: float = 6.0) -> Log:
    """fx steps 0 -> 10 N at 2 s and 10 -> -5 N at 4 s, with noise; 1 kHz."""
    t = T0 + np.arange(int(duration_s * 1000), dtype=np.int64) * MS
    rel = (t - T0) / 1e9
    fx = np.where(rel < 2, 0.0, np.where(rel < 4, 10.0, -5.0)) + np.random.default_rng(0).normal(0, 1, len(t))
    values = np.zeros((len(t), 6))
    values[:, 0] = fx
    return Log.from_streams([Stream("human/wrench", t, values, WRENCH_COLUMNS)], metadata={"log_id": "steps"})


@pytest.mark.parametrize("method", ["pelt", "binseg"])
def test_change_points_find_the_steps_and_labels_cycle(method):
    log = step_log()
    segs = from_changepoints(log, ["human/wrench:fx"], ["WH", "CD"], method=method, rate_hz=20.0)
    assert [s.label for s in segs] == ["WH", "CD", "WH"]
    assert segs[0].start_ns == log.start_ns and segs[-1].end_ns == log.end_ns
    for seg, want in zip(segs[1:], (2.0, 4.0), strict=True):
        assert abs((seg.start_ns - T0) / 1e9 - want) <= 0.05  # one sample at 20 Hz
    assert all(a.end_ns == b.start_ns for a, b in zip(segs, segs[1:], strict=False))


@pytest.mark.parametrize("model", ["l2", "rbf"])
def test_fast_pelt_equals_ruptures_pelt(model):
    import ruptures as rpt

    log = step_log(3.0)
    segs = from_changepoints(log, ["human/wrench:fx"], ["WH"], model=model, rate_hz=50.0, penalty=5.0)
    # the reference: ruptures' own Pelt on the same resampled, standardised signal
    grid = np.arange(log.start_ns, log.end_ns, 20 * MS)
    x = np.interp(grid, log["human/wrench"].t_ns, log["human/wrench"].column("fx"))
    x = ((x - x.mean()) / x.std()).reshape(-1, 1)
    want = rpt.Pelt(model=model, min_size=25, jump=1).fit(x).predict(pen=5.0)[:-1]
    assert [s.start_ns for s in segs[1:]] == [int(grid[b]) for b in want] and want


def test_change_points_options_are_checked():
    log = step_log(3.0)
    assert len(from_changepoints(log, ["human/wrench"], ["WH"], method="binseg", n_bkps=1)) == 2
    with pytest.raises(ValueError, match="binseg"):
        from_changepoints(log, ["human/wrench"], ["WH"], n_bkps=1)
    with pytest.raises(ValueError, match="no column 'fq'"):
        from_changepoints(log, ["human/wrench:fq"], ["WH"])
    with pytest.raises(ValueError, match="no stream 'hand/pose'"):
        from_changepoints(log, ["hand/pose"], ["WH"])


# -- the commands ------------------------------------------------------------------------


@pytest.fixture()
def run_on_disk(tmp_path: Path) -> tuple[Path, Path]:
    """A log file and a saved run of it whose debug/pattern is known."""
    pattern = pattern_stream([0, 0, 0, 1, 1, 2, 2, 2, 2, -1])
    world = Log.from_streams(
        [Stream("human/wrench", pattern.t_ns, np.zeros((10, 6)), WRENCH_COLUMNS)],
        segments=[
            Segment(T0, T0 + 40 * MS, "WH", "ground-truth"),
            Segment(T0 + 40 * MS, T0 + 72 * MS, "CP", "ground-truth"),
        ],
        metadata={"log_id": "trial-1"},
    )
    log_path = tmp_path / "trial.mcap"
    write_mcap(world, log_path)
    run = Run(RunConfig("test", 0, 125.0), Log.from_streams([pattern]), world)
    save_run(run, tmp_path / "run", inputs=[log_path])
    return log_path, tmp_path / "run"


def invoke(*args: str | Path):
    return runner.invoke(app, [str(a) for a in args])


def test_suggest_from_a_run_then_accept(tmp_path: Path, run_on_disk):
    log_path, run_dir = run_on_disk
    store = tmp_path / "labels"
    res = invoke(
        "label",
        "suggest",
        log_path,
        "--labels",
        store,
        "--annotator",
        "bob",
        "--from",
        "run",
        "--run",
        run_dir,
    )
    assert res.exit_code == 0, res.output
    doc = LabelStore(store).load("trial-1", "bob")
    assert doc.version == 1 and doc.label_set == "comanipulation"
    assert doc.segments == (
        Segment(T0, T0 + 24 * MS, "WH", "bob"),
        Segment(T0 + 24 * MS, T0 + 40 * MS, "CD", "bob"),
        Segment(T0 + 40 * MS, T0 + 72 * MS, "CP", "bob"),
    )
    assert doc.suggested == (True, True, True)

    res = invoke("label", "accept", "trial-1", "--labels", store, "--annotator", "bob", "--index", "1")
    assert res.exit_code == 0, res.output
    doc = LabelStore(store).load("trial-1", "bob")
    assert doc.version == 2 and doc.suggested == (True, False, True)
    # by log file, all of them
    res = invoke("label", "accept", log_path, "--labels", store, "--annotator", "bob", "--all")
    assert res.exit_code == 0, res.output
    doc = LabelStore(store).load("trial-1", "bob")
    assert doc.version == 3 and doc.suggested == (False, False, False)
    assert [d.version for d in LabelStore(store).history("trial-1", "bob")] == [1, 2, 3]
    res = invoke("label", "accept", "trial-1", "--labels", store, "--annotator", "bob", "--all")
    assert res.exit_code == 2 and "no suggestions" in res.output


def test_suggest_with_own_classes_and_min_duration(tmp_path: Path, run_on_disk):
    log_path, run_dir = run_on_disk
    store = tmp_path / "labels"
    res = invoke(
        "label", "suggest", log_path, "--labels", store, "--annotator", "bob", "--from", "run",
        "--run", run_dir, "--classes", "CP,CD,WH", "--min-s", "0.02",
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    doc = LabelStore(store).load("trial-1", "bob")
    assert [(s.label, s.start_ns - T0) for s in doc.segments] == [("CP", 0), ("WH", 40 * MS)]


def test_suggest_from_ground_truth_and_errors(tmp_path: Path, run_on_disk):
    log_path, run_dir = run_on_disk
    store = tmp_path / "labels"
    args = ["label", "suggest", log_path, "--labels", store, "--annotator", "carol"]
    res = invoke(*args, "--from", "ground-truth")
    assert res.exit_code == 0, res.output
    doc = LabelStore(store).load("trial-1", "carol")
    assert [(s.label, s.annotator) for s in doc.segments] == [("WH", "carol"), ("CP", "carol")]
    assert doc.suggested == (True, True)
    # a second suggestion replaces the first: still two segments, version 2
    assert invoke(*args, "--from", "ground-truth").exit_code == 0
    doc = LabelStore(store).load("trial-1", "carol")
    assert doc.version == 2 and len(doc.segments) == 2
    # labels outside the label set are refused, naming the label
    res = invoke(*args, "--from", "run", "--run", run_dir, "--classes", "WH,XX,CP")
    assert res.exit_code == 2 and "'XX'" in res.output
    res = invoke(*args, "--from", "guess")
    assert res.exit_code == 2 and "--from must be one of" in res.output
    res = invoke(*args, "--from", "run", "--run", run_dir, "--stream", "debug/none")
    assert res.exit_code == 2 and "no stream 'debug/none'" in res.output


def test_suggest_from_change_points(tmp_path: Path):
    log_path = tmp_path / "steps.mcap"
    write_mcap(step_log(), log_path)
    store = tmp_path / "labels"
    res = invoke(
        "label", "suggest", log_path, "--labels", store, "--annotator", "bob", "--from", "changepoints",
        "--streams", "human/wrench:fx", "--label", "CD", "--method", "binseg", "--n-bkps", "2",
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    doc = LabelStore(store).load("steps", "bob")
    assert [s.label for s in doc.segments] == ["CD", "CD", "CD"] and all(doc.suggested)


@pytest.mark.parametrize("cmd", ["suggest", "accept", "view"])
def test_new_commands_have_help(cmd: str):
    res = invoke("label", cmd, "--help")
    assert res.exit_code == 0 and "Usage" in res.output
