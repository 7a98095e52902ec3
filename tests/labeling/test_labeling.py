"""The label store: versions, conflicts, undo, atomic saves (a killed save loses nothing), validation."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace

import pytest

from replay.labeling import LabelConflict, LabelDoc, LabelSet, LabelStore, label_sets, validate
from replay.labeling.schema import Label
from replay.log import Segment

WH, CD = Segment(0, 100, "WH", "expert"), Segment(100, 250, "CD", "expert")


def test_save_load_and_versions(tmp_path):
    store = LabelStore(tmp_path)
    doc = store.load("trial1", "expert")
    assert doc.version == 0 and doc.segments == ()
    v1 = store.save(replace(doc, segments=(WH,), label_set="comanipulation"))
    v2 = store.save(replace(v1, segments=(WH, CD)))
    assert (v1.version, v2.version) == (1, 2)
    assert store.load("trial1", "expert") == v2
    assert [d.version for d in store.history("trial1", "expert")] == [1, 2]
    assert store.annotators("trial1") == ["expert"]


def test_a_save_based_on_an_old_version_is_refused(tmp_path):
    store = LabelStore(tmp_path)
    base = store.save(LabelDoc("trial1", "expert", (WH,)))
    tab_a, tab_b = base, base  # two tabs opened version 1
    store.save(replace(tab_a, segments=(WH, CD)))
    with pytest.raises(LabelConflict, match="based on version 1, but version 2 was saved meanwhile"):
        store.save(replace(tab_b, segments=()))
    assert store.load("trial1", "expert").segments == (WH, CD)  # nothing silently applied


def test_undo_restores_the_previous_version_as_a_new_one(tmp_path):
    store = LabelStore(tmp_path)
    v1 = store.save(LabelDoc("t", "novice", (WH,)))
    v2 = store.save(replace(v1, segments=(WH, CD)))
    v3 = store.undo("t", "novice", based_on=v2.version)
    assert v3.version == 3 and v3.segments == (WH,) and v3.note == "undo of v2"
    assert [d.segments for d in store.history("t", "novice")] == [(WH,), (WH, CD), (WH,)]
    with pytest.raises(LabelConflict):
        store.undo("t", "novice", based_on=2)  # version 3 exists: this undo is stale


def test_names_cannot_leave_the_store(tmp_path):
    store = LabelStore(tmp_path / "labels")
    for bad in ("../x", "a/b", "", ".hidden"):
        with pytest.raises(ValueError, match="not a safe name"):
            store.load(bad, "expert")
    with pytest.raises(ValueError, match="annotator"):
        store.save(LabelDoc("ok", "../../etc"))


KILLER = r"""
import sys
from replay.labeling import LabelDoc, LabelStore
from replay.log import Segment
store = LabelStore(sys.argv[1])
doc = store.load("big", "expert")
segs = tuple(Segment(i * 10, i * 10 + 5, "WH", "expert", note="x" * 200) for i in range(300_000))
print("saving", flush=True)
store.save(LabelDoc("big", "expert", segs, doc.version))
print("saved", flush=True)
"""


def test_a_killed_save_leaves_the_previous_version_intact(tmp_path):
    store = LabelStore(tmp_path)
    before = store.save(LabelDoc("big", "expert", (WH, CD)))
    proc = subprocess.Popen([sys.executable, "-c", KILLER, str(tmp_path)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "saving"
    folder = tmp_path / "big"
    deadline = time.monotonic() + 30
    while not any(p.name.startswith(".") for p in folder.iterdir()) and time.monotonic() < deadline:
        time.sleep(0.001)  # wait until the temporary file of the new version exists
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    proc.stdout.close()
    assert proc.returncode == -signal.SIGKILL
    after = store.load("big", "expert")
    assert after == before  # the current file is the old version, whole
    json.loads((folder / "expert.json").read_text())
    # and the store still works: the next save is version 2
    assert store.save(replace(after, segments=(WH,))).version == 2


def test_validation_names_the_segment_and_the_reason():
    segs = [
        Segment(0, 100, "WH", "a"),
        Segment(50, 120, "CD", "a"),
        Segment(60, 80, "CD", "b"),
        Segment(200, 190, "WH", "a"),
        Segment(300, 400, "XX", "a"),
        Segment(900, 1200, "CP", "a"),
    ]
    problems = [str(p) for p in validate(segs, label_sets()["comanipulation"], 0, 1000)]
    assert "segment 1 (CD 50..120 ns): overlaps segment 0 of the same annotator" in problems
    assert "segment 3 (WH 200..190 ns): ends before it starts" in problems
    assert "segment 4 (XX 300..400 ns): label 'XX' is not in the label set 'comanipulation'" in problems
    assert "segment 5 (CP 900..1200 ns): lies (partly) outside the log" in problems
    assert not any(p.startswith("segment 2 ") for p in problems)  # another annotator may overlap
    assert validate([WH, CD], label_sets()["comanipulation"], 0, 250) == []


def test_label_sets_refuse_duplicate_hotkeys():
    with pytest.raises(ValueError, match="hotkey 'a' is used twice"):
        LabelSet("x", (Label("one", "#000", "a"), Label("two", "#fff", "a")))
    s = label_sets()["reaching"]
    assert LabelSet.from_json(json.loads(json.dumps(s.to_json()))) == s


def _segments(labels, annotator, step=10):
    """Consecutive one-sample segments (``step`` ns each) from a list of labels (None: a gap)."""
    return [Segment(i * step, (i + 1) * step, lab, annotator) for i, lab in enumerate(labels) if lab]


def test_kappa_matches_the_textbook_example():
    from replay.labeling.agreement import agreement

    # 50 items, rater A yes/no against rater B: yes-yes 20, yes-no 5, no-yes 10, no-no 15:
    # p_o = 0.7, p_e = 0.5*0.6 + 0.5*0.4 = 0.5, kappa = 0.4 (the worked example in Cohen's
    # kappa's usual textbook presentations)
    a = ["yes"] * 25 + ["no"] * 25
    b = ["yes"] * 20 + ["no"] * 5 + ["yes"] * 10 + ["no"] * 15
    res = agreement(_segments(a, "A"), _segments(b, "B"), 0, 500, rate_hz=1e8)
    assert res.samples == 50
    assert res.observed == pytest.approx(0.7)
    assert res.kappa == pytest.approx(0.4)
    assert res.labels == ("no", "yes") and res.confusion == ((15, 10), (5, 20))
    assert res.per_class["yes"] == {"a": 25, "b": 30, "both": 20, "agreement": 20 / 35}


def test_boundary_offset_and_unlabelled_time():
    from replay.labeling.agreement import agreement

    a = [Segment(0, 1_000_000_000, "WH", "A"), Segment(1_000_000_000, 2_000_000_000, "CD", "A")]
    b = [Segment(100_000_000, 1_200_000_000, "WH", "B"), Segment(1_200_000_000, 2_000_000_000, "CD", "B")]
    res = agreement(a, b, rate_hz=100)
    # A's boundaries 0, 1.0, 2.0 s; B's nearest are 0.1, 1.2, 2.0 s away by 0.1, 0.2, 0
    assert res.boundary_offset_s == pytest.approx(0.1)
    assert "-" in res.labels  # B left the first 0.1 s unlabelled: a class of its own
    assert res.per_class["-"]["a"] == 0 and res.per_class["-"]["b"] == 10


def test_label_agree_command(tmp_path):
    from typer.testing import CliRunner

    from replay.cli import app

    store = LabelStore(tmp_path)
    store.save(
        LabelDoc(
            "t1", "expert", (Segment(0, 10**9, "WH", "expert"), Segment(10**9, 2 * 10**9, "CD", "expert"))
        )
    )
    store.save(LabelDoc("t1", "novice", (Segment(0, 2 * 10**9, "WH", "novice"),)))
    res = CliRunner().invoke(
        app, ["label", "agree", "expert", "novice", "--labels", str(tmp_path), "--log", "t1", "--json"]
    )
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["observed"] == pytest.approx(0.5) and out["samples"] == 200
    res = CliRunner().invoke(
        app, ["label", "agree", "expert", "ghost", "--labels", str(tmp_path), "--log", "t1"]
    )
    assert res.exit_code == 2 and "no labels of t1 by ghost" in res.output


def test_merge_keeps_agreement_and_applies_the_rule():
    from replay.labeling.agreement import merge

    a = _segments(["WH", "WH", "CD", "CD", None], "A", step=10**9)
    b = _segments(["WH", "CD", "CD", None, "CP"], "B", step=10**9)
    s = 10**9
    # one side unlabelled is no dispute (seconds 3 and 4); seconds 1 is
    got = [(x.start_ns // s, x.end_ns // s, x.label) for x in merge(a, b, rate_hz=10)]
    assert got == [(0, 1, "WH"), (1, 2, "disputed"), (2, 4, "CD"), (4, 5, "CP")]
    assert [x.label for x in merge(a, b, "prefer-b", rate_hz=10)] == ["WH", "CD", "CP"]
    assert [(x.start_ns // s, x.end_ns // s, x.label) for x in merge(a, b, "prefer-a", rate_hz=10)] == [
        (0, 2, "WH"),
        (2, 4, "CD"),
        (4, 5, "CP"),
    ]
    with pytest.raises(ValueError, match="rule must be"):
        merge(a, b, "vote")


def test_segments_csv_round_trip_and_errors(tmp_path):
    from replay.labeling.interchange import read_segments_csv, write_segments_csv

    origin = 1_767_225_600_000_000_000
    segs = [
        Segment(origin + 123_456_789, origin + 2_000_000_001, "WH", "expert", 0.75, "clear, fast"),
        Segment(origin + 2_000_000_001, origin + 3 * 10**9, "CD", "expert"),
    ]
    write_segments_csv(segs, tmp_path / "s.csv", origin)
    assert (tmp_path / "s.csv").read_text().splitlines()[
        1
    ] == '0.123456789,2.000000001,WH,expert,0.75,"clear, fast"'
    assert read_segments_csv(tmp_path / "s.csv", origin) == segs
    (tmp_path / "bad.csv").write_text("start_s,end_s,label\n0,1,WH\n1,soon,CD\n")
    with pytest.raises(ValueError, match=r"bad.csv: row 3, column end_s: not a time in seconds: 'soon'"):
        read_segments_csv(tmp_path / "bad.csv")


def test_label_merge_import_export_commands(tmp_path):
    from typer.testing import CliRunner

    from replay.cli import app

    run = CliRunner().invoke
    (tmp_path / "a.csv").write_text("start_s,end_s,label\n0,1,WH\n1,2,CD\n")
    (tmp_path / "b.csv").write_text("start_s,end_s,label\n0,1.5,WH\n1.5,2,CD\n")
    store_dir = tmp_path / "labels"
    for who, f in (("expert", "a.csv"), ("novice", "b.csv")):
        res = run(
            app,
            [
                "label",
                "import",
                who,
                str(tmp_path / f),
                "--labels",
                str(store_dir),
                "--log",
                "t1",
                "--label-set",
                "comanipulation",
            ],
        )
        assert res.exit_code == 0, res.output
    res = run(
        app,
        [
            "label",
            "merge",
            "expert",
            "novice",
            "--labels",
            str(store_dir),
            "--log",
            "t1",
            "--rule",
            "prefer-a",
        ],
    )
    assert res.exit_code == 0, res.output
    res = run(
        app,
        ["label", "export", "consensus", str(tmp_path / "c.csv"), "--labels", str(store_dir), "--log", "t1"],
    )
    assert res.exit_code == 0, res.output
    assert (tmp_path / "c.csv").read_text().splitlines()[1:] == ["0,1,WH,consensus,,", "1,2,CD,consensus,,"]
    (tmp_path / "bad.csv").write_text("start_s,end_s,label\n0,1,WH\n0.5,2,XX\n")
    res = run(
        app,
        [
            "label",
            "import",
            "x",
            str(tmp_path / "bad.csv"),
            "--labels",
            str(store_dir),
            "--log",
            "t1",
            "--label-set",
            "comanipulation",
        ],
    )
    assert res.exit_code == 2 and "label 'XX' is not in the label set" in res.output
    assert LabelStore(store_dir).load("t1", "x").version == 0  # nothing saved
