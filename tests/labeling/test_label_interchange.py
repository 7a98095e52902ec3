"""Labels in and out: Label Studio time-series JSON, and the /hrc_replay/labels channel in MCAP."""

from __future__ import annotations

import json
import re
from dataclasses import replace
from pathlib import Path

import pytest
from mcap.reader import make_reader
from typer.testing import CliRunner

from replay.cli import app
from replay.labeling import LabelDoc, LabelStore
from replay.labeling.label_channel import LABEL_TOPIC, read_label_docs, write_mcap_with_labels
from replay.labeling.label_studio import read_label_studio, to_label_studio, write_label_studio
from replay.log import Log, Segment
from replay.readers import open_log
from replay.readers.writers import write_mcap
from replay.testing.synthetic import comanipulation_like

runner = CliRunner()
T0 = 1_767_225_600_000_000_000


def invoke(*args: str | Path):
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture()
def doc() -> LabelDoc:
    # times to the ns, a confidence, a note, accepted segments and suggestions
    return LabelDoc(
        "trial-1",
        "bob",
        (
            Segment(T0 + 1, T0 + 1_234_567_891, "WH", "bob", 0.75, "hand slipped, café"),
            Segment(T0 + 1_234_567_891, T0 + 2_000_000_000, "CD", "bob"),
            Segment(T0 + 2_000_000_000, T0 + 2_999_999_999, "CP", "bob", 0.1),
        ),
        version=3,
        label_set="comanipulation",
        suggested=(False, True, False),
    )


# -- Label Studio ------------------------------------------------------------------------


def test_label_studio_round_trip_equals_the_input(tmp_path: Path, doc: LabelDoc):
    path = tmp_path / "ls.json"
    write_label_studio(doc, path, origin_ns=T0)
    back = read_label_studio(path, "trial-1")
    assert [s for s, _ in back] == [replace(s, annotator="") for s in doc.segments]
    assert tuple(f for _, f in back) == doc.suggested


def test_label_studio_file_is_in_label_studios_shape(tmp_path: Path, doc: LabelDoc):
    (task,) = to_label_studio(doc, T0)
    assert task["data"] == {"log_id": "trial-1", "annotator": "bob", "origin_ns": T0}
    (ann,) = task["annotations"]
    first = ann["result"][0]
    assert first["type"] == "timeserieslabels"
    assert first["value"] == {"start": 1e-9, "end": 1.234567891, "instant": False, "timeserieslabels": ["WH"]}
    assert first["score"] == 0.75 and first["meta"] == {"text": ["hand slipped, café"]}
    # the suggestion is a prediction (Label Studio's pre-annotation), not the annotation
    (pred,) = task["predictions"]
    assert [r["value"]["timeserieslabels"] for r in pred["result"]] == [["CD"]]
    assert [r["value"]["timeserieslabels"] for r in ann["result"]] == [["WH"], ["CP"]]


def test_label_studio_origin_too_far_is_refused(doc: LabelDoc):
    with pytest.raises(ValueError, match="segment 0.*too far from the origin"):
        to_label_studio(doc, 0)


def test_label_studio_origin_comes_from_the_file_unless_given(tmp_path: Path, doc: LabelDoc):
    path = tmp_path / "ls.json"
    write_label_studio(doc, path, origin_ns=T0)
    assert read_label_studio(path)[0][0].start_ns == T0 + 1
    assert read_label_studio(path, origin_ns=0)[0][0].start_ns == 1


def task_file(tmp_path: Path, tasks) -> Path:
    path = tmp_path / "tasks.json"
    path.write_text(json.dumps(tasks))
    return path


def good_item(start=0.5, end=1.0, label="WH") -> dict:
    value = {"start": start, "end": end, "instant": False, "timeserieslabels": [label]}
    return {"type": "timeserieslabels", "from_name": "label", "to_name": "ts", "value": value}


def test_malformed_json_names_file_and_line(tmp_path: Path):
    path = tmp_path / "broken.json"
    path.write_text('[{"annotations": [\n  {"result": [}\n]}]')
    with pytest.raises(ValueError, match=r"broken\.json: not valid JSON.*line 2"):
        read_label_studio(path)


@pytest.mark.parametrize(
    ("bad", "place", "why"),
    [
        ({"value": {"end": 1.0, "timeserieslabels": ["WH"]}}, "result[0]", "value.start is not a number"),
        ({"value": {"start": "x", "end": 1.0, "timeserieslabels": ["WH"]}}, "result[0]", "value.start"),
        (
            {"value": {"start": 0, "end": 1, "timeserieslabels": ["WH", "CD"]}},
            "result[0]",
            "a list of one label",
        ),
        (
            {"value": {"start": 1, "end": 1, "instant": True, "timeserieslabels": ["WH"]}},
            "result[0]",
            "instant",
        ),
        (
            {"value": {"start": 0, "end": 1, "timeserieslabels": ["WH"]}, "score": "high"},
            "result[0]",
            "score",
        ),
    ],
)
def test_a_malformed_task_names_file_and_task_index(tmp_path: Path, bad: dict, place: str, why: str):
    item = {"type": "timeserieslabels", **bad}
    tasks = [
        {"data": {}, "annotations": [{"result": [good_item()]}]},
        {"data": {}, "annotations": [{"result": [item]}]},
    ]
    path = task_file(tmp_path, tasks)
    with pytest.raises(
        ValueError, match=rf"tasks\.json: task 1, annotations\[0\]\.{re.escape(place)}.*{why}"
    ):
        read_label_studio(path)


def test_other_logs_cancelled_annotations_and_other_result_types_are_skipped(tmp_path: Path):
    tasks = [
        {"data": {"log_id": "other"}, "annotations": [{"result": [good_item(0, 9, "CP")]}]},
        {
            "data": {"log_id": "trial-1"},
            "annotations": [
                {"was_cancelled": True, "result": [good_item(0, 9, "CD")]},
                {"result": [{"type": "choices", "value": {"choices": ["good"]}}, good_item(2, 3)]},
            ],
            "predictions": [{"result": [good_item(0.25, 1.5, "CD")]}],
        },
    ]
    path = task_file(tmp_path, tasks)
    got = read_label_studio(path, "trial-1", origin_ns=T0)
    assert got == [
        (Segment(T0 + 250_000_000, T0 + 1_500_000_000, "CD"), True),
        (Segment(T0 + 2 * 10**9, T0 + 3 * 10**9, "WH"), False),
    ]
    with pytest.raises(ValueError, match="no task is of log 'nobody'"):
        read_label_studio(path, "nobody")
    with pytest.raises(ValueError, match="expected a list of tasks"):
        read_label_studio(task_file(tmp_path, {"tasks": []}))


def test_label_commands_move_label_studio_files(tmp_path: Path, doc: LabelDoc):
    store_dir = tmp_path / "labels"
    LabelStore(store_dir).save(LabelDoc("trial-1", "bob", doc.segments, 0, doc.label_set, "", doc.suggested))
    out = tmp_path / "bob.json"
    common = ["--labels", store_dir, "--log", "trial-1"]
    res = invoke("label", "export", "bob", out, *common, "--format", "label-studio", "--origin-ns", T0)
    assert res.exit_code == 0, res.output
    res = invoke(
        "label", "import", "alice", out, *common, "--format", "label-studio", "--label-set", "comanipulation"
    )
    assert res.exit_code == 0, res.output
    alice = LabelStore(store_dir).load("trial-1", "alice")
    assert alice.segments == tuple(replace(s, annotator="alice") for s in doc.segments)
    assert alice.suggested == doc.suggested and alice.version == 1
    # a CSV import after it leaves no stale suggestion flags behind
    csv = tmp_path / "bob.csv"
    assert invoke("label", "export", "bob", csv, *common, "--origin-ns", T0).exit_code == 0
    assert invoke("label", "import", "alice", csv, *common, "--origin-ns", T0).exit_code == 0
    alice = LabelStore(store_dir).load("trial-1", "alice")
    assert alice.version == 2 and alice.suggested == (False, False, False)
    res = invoke("label", "export", "bob", out, *common, "--format", "xml")
    assert res.exit_code == 2 and "--format must be csv or label-studio" in res.output
    res = invoke("label", "export", "bob", out, *common, "--format", "label-studio")
    assert res.exit_code == 2 and "too far from the origin" in res.output


# -- the MCAP label channel ----------------------------------------------------------------


@pytest.fixture()
def log() -> Log:
    return comanipulation_like(1.0, seed=3, log_id="trial-1")  # segments by "synthetic"


def docs_for(log: Log) -> list[LabelDoc]:
    t0 = log.start_ns
    return [
        LabelDoc(
            "trial-1",
            "bob",
            (
                Segment(t0, t0 + 400_000_000, "WH", "bob", 0.5, "first"),
                Segment(t0 + 400_000_000, t0 + 10**9, "CD", "bob"),
            ),
            version=2,
            label_set="comanipulation",
            suggested=(False, True),
        ),
        LabelDoc("trial-1", "alice", (Segment(t0 + 5, t0 + 50, "CP", "alice"),), version=7),
    ]


def test_labels_channel_reads_back_as_segments(tmp_path: Path, log: Log):
    path = tmp_path / "with_labels.mcap"
    docs = docs_for(log)
    write_mcap_with_labels(log, path, docs)
    back = open_log(path)
    # the log's own segments first, then the channel's (annotators in name order)
    assert back.segments == log.segments + docs[1].segments + docs[0].segments
    assert back.streams == log.streams and back.events == log.events and back.metadata == log.metadata
    assert not back.warnings
    # the documents, suggested flags and versions included
    got = {d.annotator: d for d in read_label_docs(path)}
    assert got["bob"].segments == docs[0].segments and got["bob"].suggested == (False, True)
    assert got["bob"].version == 2 and got["bob"].label_set == "comanipulation"
    assert got["alice"].segments == docs[1].segments and got["alice"].log_id == "trial-1"


def test_labels_channel_is_json_with_a_json_schema(tmp_path: Path, log: Log):
    path = tmp_path / "with_labels.mcap"
    write_mcap_with_labels(log, path, docs_for(log))
    with open(path, "rb") as f:  # the mcap library's own reader
        msgs = [(s, c, m) for s, c, m in make_reader(f).iter_messages(topics=[LABEL_TOPIC])]
    assert len(msgs) == 3
    schema, channel, _ = msgs[0]
    assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
    assert set(json.loads(schema.data)["required"]) >= {
        "annotator",
        "label",
        "start_ns",
        "end_ns",
        "suggested",
    }
    bodies = {}
    for _, _, m in msgs:
        body = json.loads(m.data)
        bodies[f"{body['annotator']}{body['start_ns']}"] = (body, m)
    alice, msg = bodies[f"alice{log.start_ns + 5}"]
    # one message per segment, stamped at its start
    assert msg.log_time == alice["start_ns"] and alice["end_ns"] == log.start_ns + 50
    assert alice["label"] == "CP" and alice["suggested"] is False and alice["version"] == 7
    bob, _ = bodies[f"bob{log.start_ns + 400_000_000}"]
    assert bob["suggested"] is True and bob["confidence"] is None and bob["note"] == ""


def test_store_labels_replace_the_logs_own_by_the_same_annotator(tmp_path: Path, log: Log):
    mine = LabelDoc("trial-1", "synthetic", (Segment(log.start_ns, log.start_ns + 9, "CP", "synthetic"),), 1)
    path = tmp_path / "a.mcap"
    write_mcap_with_labels(log, path, [mine])
    assert open_log(path).segments == mine.segments
    # twice gives the same bytes
    again = tmp_path / "b.mcap"
    write_mcap_with_labels(log, again, [mine])
    assert path.read_bytes() == again.read_bytes()


def test_convert_with_labels(tmp_path: Path, log: Log):
    src = tmp_path / "in.mcap"
    write_mcap(log, src)
    store = LabelStore(tmp_path / "labels")
    for d in docs_for(log):
        store.save(LabelDoc(d.log_id, d.annotator, d.segments, 0, d.label_set, "", d.suggested))
    dst = tmp_path / "out.mcap"
    res = invoke("convert", src, dst, "--labels", tmp_path / "labels")
    assert res.exit_code == 0, res.output
    docs = docs_for(log)
    assert open_log(dst).segments == log.segments + docs[1].segments + docs[0].segments
    # converting the result again with the same store does not repeat the labels
    dst2 = tmp_path / "out2.mcap"
    assert invoke("convert", dst, dst2, "--labels", tmp_path / "labels").exit_code == 0
    assert open_log(dst2).segments == open_log(dst).segments
    res = invoke("convert", src, tmp_path / "out.parquet", "--labels", tmp_path / "labels")
    assert res.exit_code == 2 and "only MCAP" in res.output
