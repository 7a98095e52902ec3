"""Replay, then hand over (``replay run LOG --closed-loop --from S --partner F``) and replay fidelity
(``replay fidelity``), on the reaching scenario: the replayed part is the open-loop replay, the
hand-over is marked and recorded, the fitted person continues the recording, and the same inputs
give the same bytes."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from replay.batch import Job, replay_job
from replay.cli import app
from replay.engine import run_open_loop
from replay.fidelity import stream_error
from replay.handover import run_hand_over
from replay.partner_fit import FitError, partner_for
from replay.pipelines import make_pipeline
from replay.readers import open_log
from replay.readers.writers import write_mcap
from replay.scenarios import get_scenario, synthesize_logs

runner = CliRunner()
SEED = 3


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("handover-logs")
    for log in synthesize_logs("reaching", participants=2, trials=4, seed=SEED):
        write_mcap(log, folder / f"{log.metadata['log_id']}.mcap")
    return folder


@pytest.fixture(scope="module")
def partner(logs, tmp_path_factory):
    path = tmp_path_factory.mktemp("partner") / "partner.toml"
    res = runner.invoke(app, ["fit-partner", str(logs), "--out", str(path)])
    assert res.exit_code == 0, res.output
    return path


def _ok(*args: str) -> str:
    res = runner.invoke(app, list(args))
    assert res.exit_code == 0, res.output
    return res.output


def _plain_reach(logs) -> str:
    """A trial in which the person does not change their mind (one reach, one target)."""
    for path in sorted(logs.iterdir()):
        if not any(e.kind == "change_of_mind" for e in open_log(path).events):
            return str(path)
    raise AssertionError("every synthesised trial changed its mind")


def test_a_hand_over_is_marked_recorded_in_the_manifest_and_the_same_bytes_twice(logs, partner, tmp_path):
    log = _plain_reach(logs)
    for out in ("a", "b"):
        args = ["run", log, "-p", "complementary-goal", "--closed-loop", "--from", "0.8"]
        text = _ok(*args, "--partner", str(partner), "--out", str(tmp_path / out))
        assert "handed over at 0.800 s" in text
    a, b = tmp_path / "a", tmp_path / "b"
    for name in ("outputs.parquet", "world.parquet", "manifest.json"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    manifest = json.loads((a / "manifest.json").read_text())
    assert manifest["inputs"]["partner.toml"] == hashlib.sha256(partner.read_bytes()).hexdigest()
    assert manifest["hand_over"] == {"from_s": 0.8, "partner": "partner.toml"}
    run = replay_job(Job(log, "complementary-goal", mode="closed", from_s=0.8, partner=str(partner)))
    recorded = open_log(log)
    marks = [e for e in run.outputs.events if e.kind == "hand_over"]
    assert [e.t_ns - recorded.start_ns for e in marks] == [800_000_000]
    assert [e.kind for e in run.world.events].count("hand_over") == 1
    assert marks[0].data["partner_sha256"] == manifest["inputs"]["partner.toml"]


def test_before_the_hand_over_the_world_is_the_recording_and_the_pipeline_decides_as_in_open_loop(logs):
    path = _plain_reach(logs)
    recorded = open_log(path)
    scen = get_scenario("reaching")
    run = run_hand_over(recorded, make_pipeline("complementary-goal"), scen.hand_over_setup(), 0.8, 100.0, 0)
    t_hand = recorded.start_ns + 800_000_000
    hand_rec, hand_run = recorded["hand/pose"], run.world["hand/pose"]
    # the recording at the replayed ticks (120 Hz held at 100 Hz ticks), then the re-simulated hand
    ticks = np.arange(recorded.start_ns, t_hand, 10_000_000)
    held = hand_rec.values[np.searchsorted(hand_rec.t_ns, ticks, side="right") - 1]
    assert np.array_equal(hand_run.t_ns[: len(ticks)], ticks)
    assert np.array_equal(hand_run.values[: len(ticks)], held)
    assert (hand_run.t_ns[len(ticks) :] >= t_hand).all() and set(np.diff(hand_run.t_ns)) == {10_000_000}
    opened = run_open_loop(recorded, make_pipeline("complementary-goal"), 100.0, 0, vectorised=False)
    n = int(np.sum(run.outputs["intent/probs"].t_ns < t_hand))
    assert n == 80
    for name in ("intent/probs", "command/twist"):
        assert np.array_equal(run.outputs[name].values[:n], opened.outputs[name].values[:n], equal_nan=True)


def test_the_fitted_person_continues_a_reach_under_way_without_a_jump(logs, partner):
    path = _plain_reach(logs)
    recorded = open_log(path)
    fitted = partner_for(partner, dict(recorded.metadata), "reaching")
    scen = get_scenario("reaching")
    for from_s in (0.9, 1.1):
        run = run_hand_over(
            recorded, make_pipeline("still"), scen.hand_over_setup(), from_s, 100.0, 0, partner=fitted
        )
        t_hand = recorded.start_ns + int(from_s * 1e9)
        # the rest of the reach follows the recording to a few mm (the noise is 0.5-2 mm; the closed
        # loop moves the hand one tick after the person decides, up to about 5 mm at peak speed)
        assert stream_error(recorded, run.world, "hand/pose", 3, t_hand) < 0.006
        hand = run.world["hand/pose"]
        steps = np.linalg.norm(np.diff(hand.values[:, :3], axis=0), axis=1)
        assert steps.max() < 0.02  # m per sample: no jump where the recording hands over


def test_replay_fidelity_of_the_fitted_person_is_within_its_stated_tolerance(logs, partner, tmp_path):
    out = tmp_path / "fidelity.json"
    _ok("fidelity", str(logs), "-p", "still", "--partner", str(partner), "--out", str(out))
    result = json.loads(out.read_text())
    assert len(result["logs"]) == 8
    summary = result["summary"]["reaching"]
    assert summary["logs"] == 8
    # re-simulated from 0 s: the reach to the first target; a change of mind the recording holds
    # later is not foreseen, so trials with one stray further (docs/studies/reaching.md)
    assert summary["stream_rms"]["hand/pose (m)"] < 0.03
    plain = [r for r in result["logs"] if r["errors"]["hand/pose"]["rms"] < 0.015]
    assert len(plain) >= 4
    assert all(r["hand_over_s"] == 0.0 and r["partner"] == "partner.toml" for r in result["logs"])
    again = tmp_path / "again.json"  # without -p: the scenario's recorded pipeline, `still`
    _ok("fidelity", str(logs), "--partner", str(partner), "--out", str(again))
    assert again.read_bytes() == out.read_bytes()


def test_a_changed_partner_file_is_a_new_job(logs, partner, tmp_path):
    log = _plain_reach(logs)
    other = tmp_path / "partner.toml"
    other.write_text(partner.read_text().replace("duration_s = { value = ", "duration_s = { value = 1"))
    a = Job(log, "still", mode="closed", partner=str(partner))
    b = Job(log, "still", mode="closed", partner=str(other))
    assert a.from_s == 0.0 and a.key() != b.key()
    assert Job(log, "still", mode="closed").key() != a.key()


def test_mistakes_are_one_line_each(logs, partner, tmp_path):
    log = _plain_reach(logs)
    res = runner.invoke(app, ["run", log, "-p", "still", "--from", "1", "--out", str(tmp_path / "x")])
    assert res.exit_code != 0 and "--closed-loop" in res.output
    res = runner.invoke(
        app, ["run", log, "-p", "still", "--closed-loop", "--from", "99", "--out", str(tmp_path)]
    )
    assert res.exit_code != 0 and "after the log's end" in res.output
    bad = tmp_path / "bad.toml"
    bad.write_text('scenario = "assembly"\n[participant."1"]\ntrials = 1\n')
    with pytest.raises(FitError, match="fitted for scenario 'assembly', not 'reaching'"):
        partner_for(bad, {"participant": 1}, "reaching")
    with pytest.raises(FitError, match=r"no fit for participant '7' of the log \(fitted: 1, 2\)"):
        partner_for(partner, {"participant": 7}, "reaching")
    notes = tmp_path / "notes.toml"
    notes.write_text("not = [toml")
    with pytest.raises(FitError, match="not a readable partner file"):
        partner_for(notes, {}, "reaching")


def test_the_hand_over_tick_is_on_the_log_s_grid(logs):
    recorded = open_log(_plain_reach(logs))
    scen = get_scenario("reaching")
    run = run_hand_over(recorded, make_pipeline("still"), scen.hand_over_setup(), 0.8049, 100.0, 0)
    assert run.outputs.metadata["hand_over_s"] == pytest.approx(0.81)
    ticks = pd.Series(np.diff(run.outputs["intent/probs"].t_ns))
    assert set(ticks) == {10_000_000}


def test_compare_on_recorded_logs_hands_over_to_the_fitted_people_and_reports_fidelity(
    logs, partner, tmp_path
):
    out = tmp_path / "cmp"
    _ok(
        "compare", "--logs", str(logs), "--pipelines", "still,complementary-goal", "--closed-loop",
        "--partner", str(partner), "--from", "0.5", "--recorded-pipeline", "still", "--out", str(out),
    )  # fmt: skip
    design = json.loads((out / "design.json").read_text())
    assert design["hand_over"] == {
        "from_s": 0.5,
        "partner": "partner.toml",
        "partner_sha256": hashlib.sha256(partner.read_bytes()).hexdigest(),
    }
    fid = json.loads((out / "fidelity.json").read_text())
    assert fid["pipeline"] == "still" and len(fid["logs"]) == 8
    assert all(r["hand_over_s"] == 0.5 for r in fid["logs"])
    report = (out / "report.md").read_text()
    assert "## Hand-over and replay fidelity" in report
    assert "replayed for 0.5 s with its recorded robot" in report
    assert "| reaching | 8 | hand/pose (m) RMS error |" in report
    manifests = [json.loads(p.read_text()) for p in (out / "runs").glob("*/manifest.json")]
    assert len(manifests) == 16 and all("partner.toml" in m["inputs"] for m in manifests)


def test_a_study_file_hands_over_its_logs_and_a_hand_over_needs_the_closed_loop(logs, partner, tmp_path):
    study = tmp_path / "study.toml"
    study.write_text(
        f'name = "handed"\nloop = "closed"\n[logs]\nglob = "{logs}/*.mcap"\n'
        '[[pipelines]]\nname = "still"\n[[pipelines]]\nname = "complementary-goal"\n'
        f'[hand_over]\npartner = "{partner}"\nfrom_s = 0.8\nrecorded_pipeline = "still"\n'
    )
    _ok("compare", "--study", str(study), "--out", str(tmp_path / "out"))
    report = (tmp_path / "out" / "report.md").read_text()
    assert "replayed for 0.8 s" in report and "| reaching | 8 |" in report
    study.write_text(study.read_text().replace('loop = "closed"\n', ""))
    res = runner.invoke(app, ["compare", "--study", str(study), "--out", str(tmp_path / "x")])
    assert res.exit_code != 0
    assert f'{study}: hand_over: continues logs in closed loop: it needs loop = "closed"' in res.output


def _without_targets(log):
    return log.replace(events=tuple(e for e in log.events if e.kind != "target"))


def test_without_target_events_the_target_is_inferred_from_the_hand(logs, tmp_path):
    from replay.studies.reaching.fit import fit

    trials = [(str(p), open_log(p)) for p in sorted(logs.glob("reaching-p01-*.mcap"))]
    labelled, _ = fit(trials)
    inferred, quality = fit([(p, _without_targets(log)) for p, log in trials])
    assert quality["targets_inferred"] == len(trials)
    plain = [log for _, log in trials if not any(e.kind == "change_of_mind" for e in log.events)]
    assert plain  # the reaches fitted: to the object the hand ends at, the event's own object
    assert abs(inferred["duration_s"].value - labelled["duration_s"].value) < 1e-6
    # a hand-over mid-reach continues toward the object the hand is heading for
    recorded = open_log(_plain_reach(logs))
    scen = get_scenario("reaching")
    for log in (recorded, _without_targets(recorded)):
        run = run_hand_over(log, make_pipeline("still"), scen.hand_over_setup(), 1.0, 100.0, 0)
        taken = [e.data["object"] for e in run.world.events if e.kind == "taken"]
        assert taken == [next(e.data["object"] for e in recorded.events if e.kind == "target")]
    # at rest with no event to say what comes, the person chooses, as at a closed loop's start
    run = run_hand_over(
        _without_targets(recorded), make_pipeline("still"), scen.hand_over_setup(), 0.0, 100.0, 0
    )
    assert [e.data["by"] for e in run.world.events if e.kind == "taken"] == ["human"]


def test_the_recording_s_labels_end_at_the_hand_over(logs):
    from replay.log import Segment

    recorded = open_log(_plain_reach(logs))
    start, end = recorded.start_ns, recorded.end_ns
    labelled = recorded.replace(
        segments=(Segment(start, end, "reach", "me"), Segment(end - 1, end, "late", "me"))
    )
    scen = get_scenario("reaching")
    run = run_hand_over(labelled, make_pipeline("still"), scen.hand_over_setup(), 0.8, 100.0, 0)
    assert [(s.label, s.start_ns, s.end_ns) for s in run.world.segments] == [
        ("reach", start, start + 800_000_000)
    ]
