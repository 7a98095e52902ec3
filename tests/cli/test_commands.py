"""The engine-side commands: synth, pipelines, run, view and demo, end to end."""

from __future__ import annotations

import json

import numpy as np
from typer.testing import CliRunner

from replay.cli import app
from replay.readers import open_log

runner = CliRunner()


def test_synth_writes_one_log_per_trial_deterministically(tmp_path):
    for out in ("a", "b"):
        res = runner.invoke(
            app,
            [
                "synth",
                "reaching",
                "--out",
                str(tmp_path / out),
                "--participants",
                "2",
                "--trials",
                "2",
                "--seed",
                "3",
                "--format",
                "ros1",
            ],
        )
        assert res.exit_code == 0, res.output
    names = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert names == [f"reaching-p0{p}-t00{t}.bag" for p in (1, 2) for t in (1, 2)]
    for n in names:
        assert (tmp_path / "a" / n).read_bytes() == (tmp_path / "b" / n).read_bytes()
    log = open_log(tmp_path / "a" / names[2])
    assert log.metadata["participant"] == 2 and log.metadata["trial"] == 1
    assert [e.kind for e in log.events][0] == "target"
    assert set(log.streams) == {"hand/pose", "objects/A/pose", "objects/B/pose", "objects/C/pose"}


def test_synth_rejects_unknown_scenario(tmp_path):
    res = runner.invoke(app, ["synth", "juggling", "--out", str(tmp_path)])
    from replay.scenarios import scenarios

    known = ", ".join(scenarios())  # the message lists every registered scenario, sorted
    assert res.exit_code == 2 and f"unknown scenario 'juggling'; known: {known}" in res.output
    assert known == ", ".join(sorted(scenarios())) and "reaching" in known


def test_synth_help_names_every_scenario():
    from replay.scenarios import scenarios

    res = runner.invoke(app, ["synth", "--help"], terminal_width=200)
    assert res.exit_code == 0
    text = " ".join(res.output.split())
    missing = [name for name in scenarios() if name not in text]
    assert not missing, f"`replay synth --help` does not name {missing}"


def test_pipelines_lists_inputs_and_parameters():
    res = runner.invoke(app, ["pipelines", "--json"])
    rows = {r["name"]: r for r in json.loads(res.stdout)}
    assert rows["complementary-goal"]["inputs"] == ["hand/pose", "robot/ee_pose"]
    assert rows["nearest-goal"]["params"]["lag_s"] == 0.1


def test_run_then_view_a_run(tmp_path):
    runner.invoke(app, ["synth", "reaching", "--out", str(tmp_path / "logs")])
    log = tmp_path / "logs" / "reaching-p01-t001.mcap"
    res = runner.invoke(
        app, ["run", str(log), "-p", "nearest-goal", "--out", str(tmp_path / "run"), "--rate", "50"]
    )
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["view", str(tmp_path / "run"), "--out", str(tmp_path / "run.rrd")])
    assert res.exit_code == 0, res.output
    from rerun.chunk import RrdReader

    entities = {c.entity_path for c in RrdReader(str(tmp_path / "run.rrd")).stream()}
    assert {"/world/hand/pose", "/run/intent/A", "/world/run/target"} <= entities


def test_run_with_unknown_pipeline_is_one_line(tmp_path):
    runner.invoke(app, ["synth", "reaching", "--out", str(tmp_path)])
    res = runner.invoke(
        app, ["run", str(tmp_path / "reaching-p01-t001.mcap"), "-p", "psychic", "--out", str(tmp_path / "r")]
    )
    assert res.exit_code == 2 and "unknown pipeline 'psychic'" in res.output
    assert not (tmp_path / "r").exists()


def test_demo_writes_tables_report_and_recordings(tmp_path):
    res = runner.invoke(app, ["demo", "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    import pandas as pd

    table = pd.read_csv(tmp_path / "results.csv")
    assert set(table["pipeline"]) == {"nearest-goal", "complementary-goal"}
    assert set(table["mode"]) == {"open", "closed"}
    open_rows = table[table["mode"] == "open"]
    comp = open_rows[open_rows["pipeline"] == "complementary-goal"]["conflict_fraction"].mean()
    near = open_rows[open_rows["pipeline"] == "nearest-goal"]["conflict_fraction"].mean()
    assert comp < near
    assert "goal_accuracy" in (tmp_path / "report.md").read_text()
    assert len(list((tmp_path / "rrd").glob("*.rrd"))) == 2
    manifests = list((tmp_path / "runs").rglob("manifest.json"))
    assert len(manifests) == len(table)


def test_run_passes_pipeline_parameters(tmp_path):
    from replay.readers.writers import write_log
    from replay.studies.comanipulation.scenario import synthesize

    write_log(synthesize(1, 1, seed=0), tmp_path / "trial.mcap", "mcap")
    args = ["run", str(tmp_path / "trial.mcap"), "-p", "comanip-rb", "--rate", "125", "--out"]
    res = runner.invoke(app, [*args, str(tmp_path / "run"), "-P", "vote=5", "-P", "b_cp=240.5"])
    assert res.exit_code == 0, res.output
    params = json.loads((tmp_path / "run" / "manifest.json").read_text())["config"]["params"]
    assert params["vote"] == 5 and params["b_cp"] == 240.5
    res = runner.invoke(app, [*args, str(tmp_path / "bad"), "-P", "vote"])
    assert res.exit_code == 2 and "pipeline parameter 'vote' is not NAME=VALUE" in res.output
    res = runner.invoke(app, [*args, str(tmp_path / "bad"), "-P", "nope=1"])
    assert res.exit_code == 2 and "has no parameter 'nope'" in res.output
    assert not (tmp_path / "bad").exists()


def test_run_ticks_at_the_scenarios_control_rate_by_default(tmp_path):
    from replay.readers.writers import write_log
    from replay.run import load_run
    from replay.studies.comanipulation.scenario import CONTROL_HZ, synthesize

    write_log(synthesize(1, 1, seed=0), tmp_path / "trial.mcap", "mcap")
    res = runner.invoke(
        app, ["run", str(tmp_path / "trial.mcap"), "-p", "comanip-passive", "--out", str(tmp_path / "r")]
    )
    assert res.exit_code == 0, res.output
    run = load_run(tmp_path / "r")
    assert run.config.rate_hz == CONTROL_HZ == 125.0
    t = run.outputs["command/twist"].t_ns
    assert set(np.diff(t).tolist()) == {8_000_000}  # 125 Hz ticks, not the generic 100 Hz
