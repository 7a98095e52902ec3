"""Rerun views of labels: one entity per annotator, and the disagreement of two, read back from the .rrd."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from replay.cli import app
from replay.labeling import LabelDoc, LabelStore
from replay.labeling.views import Disagreement, disagreements, labels_to_rrd
from replay.log import Log, Segment
from replay.readers.writers import write_mcap
from replay.testing.synthetic import comanipulation_like
from tests.viz.test_viz import flat, read, static, times

MS = 1_000_000


@pytest.fixture(scope="module")
def log() -> Log:
    return comanipulation_like(1.0, seed=2, log_id="trial-1")


def docs_for(log: Log) -> list[LabelDoc]:
    t0 = log.start_ns
    alice = (Segment(t0, t0 + 500 * MS, "WH"), Segment(t0 + 500 * MS, t0 + 900 * MS, "CD"))
    bob = (Segment(t0, t0 + 300 * MS, "WH"), Segment(t0 + 300 * MS, t0 + 900 * MS, "CD"))
    return [
        LabelDoc("trial-1", "alice", alice, 2),
        LabelDoc("trial-1", "bob", bob, 1, suggested=(False, True)),
    ]


def test_disagreements_are_the_intervals_where_labels_differ():
    a = [Segment(0, 50 * MS, "WH"), Segment(50 * MS, 90 * MS, "CD")]
    b = [Segment(0, 30 * MS, "WH"), Segment(30 * MS, 80 * MS, "CD")]
    got = disagreements(a, b, 0, 100 * MS, rate_hz=1000.0)
    assert got == [
        Disagreement(30 * MS, 50 * MS, "WH", "CD"),
        # unlabelled time is a class of its own
        Disagreement(80 * MS, 90 * MS, "CD", "-"),
    ]
    assert disagreements(a, a, 0, 100 * MS) == []


def test_each_annotator_has_an_entity_and_the_disagreement_is_marked(tmp_path: Path, log: Log):
    path = labels_to_rrd(log, docs_for(log), tmp_path / "labels.rrd", rate_hz=100.0)
    data = read(path)
    t0 = log.start_ns
    for who in ("alice", "bob"):
        texts = [row[0] for row in data[f"/labels/{who}"]["TextLog:text"].to_pylist()]
        assert texts == ["WH start", "WH end", "CD start", "CD end"], who
    # the log's own segments (by "synthetic") are still drawn
    assert "/labels/synthetic" in data
    # bob's CD is a suggestion
    sugg = data["/labels/bob/suggested"]
    assert [r[0] for r in sugg["TextLog:text"].to_pylist()] == ["CD suggested"]
    assert times(sugg).tolist() == [t0 + 300 * MS]
    assert "/labels/alice/suggested" not in data
    # disagreement: 300..500 ms (alice WH, bob CD)
    dis = data["/labels/disagreement"]
    assert [r[0] for r in dis["TextLog:text"].to_pylist()] == ["alice: WH / bob: CD", "agree"]
    assert times(dis).tolist() == [t0 + 300 * MS, t0 + 500 * MS]
    active = data["/labels/disagreement/active"]
    t, v = times(active), flat(active, "Scalars:scalars")
    inside = (t >= t0 + 300 * MS) & (t < t0 + 500 * MS)
    assert np.all(v[inside] == 1.0) and np.all(v[~inside] == 0.0) and inside.any()
    assert t.min() == t0 and t.max() == log.end_ns
    assert "/labels/disagreement/active" in static(path)  # its legend


def test_a_pair_must_have_labels(tmp_path: Path, log: Log):
    with pytest.raises(ValueError, match="no labels by 'carol'"):
        labels_to_rrd(log, docs_for(log), tmp_path / "x.rrd", pair=("alice", "carol"))
    # a chosen pair may include the log's own annotator
    data = read(labels_to_rrd(log, docs_for(log), tmp_path / "y.rrd", pair=("alice", "synthetic")))
    assert "/labels/disagreement" in data


def test_label_view_command(tmp_path: Path, log: Log):
    src = tmp_path / "trial.mcap"
    write_mcap(log, src)
    store = LabelStore(tmp_path / "labels")
    for d in docs_for(log):
        store.save(LabelDoc(d.log_id, d.annotator, d.segments, 0, suggested=d.suggested))
    out = tmp_path / "view.rrd"
    res = CliRunner().invoke(
        app, ["label", "view", str(src), "--labels", str(tmp_path / "labels"), "--out", str(out)]
    )
    assert res.exit_code == 0, res.output
    data = read(out)
    assert {"/labels/alice", "/labels/bob", "/labels/disagreement"} <= set(data)
    res = CliRunner().invoke(
        app,
        [
            "label",
            "view",
            str(src),
            "--labels",
            str(tmp_path / "labels"),
            "--out",
            str(out),
            "--pair",
            "alice",
        ],
    )
    assert res.exit_code == 2 and "--pair takes two annotators" in res.output
