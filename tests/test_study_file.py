"""Study files: ours load, ``compare --study`` reproduces ``--preset`` exactly, a user's own design
over their own logs runs, and every mistake is one line naming the file and the key."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from replay.cli import app
from replay.readers.writers import write_log
from replay.scenarios import synthesize_logs
from replay.study import StudyError, get_study, load_study, studies, study_from_dict

runner = CliRunner()
SHIPPED = Path(__file__).resolve().parents[1] / "replay" / "studies"
OURS = ("assembly", "comanipulation", "cotransport", "pick-and-place", "reaching-baselines")
OURS += ("reaching-baselines-closed",)


@pytest.mark.parametrize("name", OURS)
def test_each_shipped_study_file_loads_by_name(name):
    study = get_study(name)
    assert study.name == name and study.source is not None and study.source.is_relative_to(SHIPPED)
    assert load_study(study.source) == study and study.logs is None and study.pipelines


def test_every_shipped_file_is_an_entry_point():
    # every TOML file of a study folder but the co-manipulation layout (data, not a design)
    files = {p.resolve() for p in SHIPPED.glob("*/*.toml") if p.name != "layout.toml"}
    assert {s.source for s in studies().values() if s.source in files} == files
    assert set(OURS) <= set(studies())


def test_params_and_training_are_as_the_presets_had_them():
    study = get_study("comanipulation")
    assert study.params() == {
        "comanip-ml": {"vote": 10, "features": "all"},
        "comanip-rb": {"vote": 10, "variant": "thesis"},  # the thesis's rule set (issue #17)
    }
    assert study.analysis == "rm-anova-hf" and study.sensitivity is not None
    assert study.training is not None and study.training.step.endswith(":train_comanipulation")
    assert get_study("cotransport").first_trial == 101


def _compare(*args: str) -> None:
    res = runner.invoke(app, ["compare", *args])
    assert res.exit_code == 0, res.output


@pytest.mark.parametrize(
    "name, shrink",
    [
        ("reaching-baselines", ["--participants", "2", "--trials", "2"]),
        ("assembly", ["--participants", "2"]),
    ],
)
def test_a_copied_study_file_reproduces_the_preset_exactly(name, shrink, tmp_path):
    copy = tmp_path / "mine" / "study.toml"
    copy.parent.mkdir()
    shutil.copyfile(get_study(name).source, copy)
    _compare("--preset", name, "--out", str(tmp_path / "preset"), *shrink)
    _compare("--study", str(copy), "--out", str(tmp_path / "study"), *shrink)
    a, b = (tmp_path / d / "metrics.parquet" for d in ("preset", "study"))
    assert a.read_bytes() == b.read_bytes()
    design = json.loads((tmp_path / "study" / "design.json").read_text())
    assert design["preset"] == name and design["provenance"]["study"].startswith("study.toml sha256:")


USER_STUDY = """\
name = "my-reaching"
summary = "my controller against the complementary baseline, on my own logs"
scenario = "reaching"
metrics = ["intent"]

[logs]
glob = "logs/*.mcap"

[[pipelines]]
name = "nearest-goal"
params = { gain = 1.5, max_speed = 0.2 }

[[pipelines]]
name = "complementary-goal"
"""


def test_a_users_study_over_their_own_logs_runs(tmp_path):
    folder = tmp_path / "mine"
    (folder / "logs").mkdir(parents=True)
    for log in synthesize_logs("reaching", participants=2, trials=1, seed=3):
        write_log(log, folder / "logs" / f"{log.metadata['log_id']}.mcap", "mcap")
    (folder / "study.toml").write_text(USER_STUDY)
    _compare("--study", str(folder / "study.toml"), "--out", str(tmp_path / "out"))
    df = pd.read_parquet(tmp_path / "out" / "metrics.parquet")
    from replay.metrics import metrics

    intent = {m.name for m in metrics().values() if m.family == "intent"}
    assert set(df["metric"]) <= intent and set(df["metric"])
    assert df["log_id"].nunique() == 2 and set(df["pipeline"]) == {"nearest-goal", "complementary-goal"}
    design = json.loads((tmp_path / "out" / "design.json").read_text())
    assert design["preset"] == "my-reaching" and design["mode"] == "open" and "shrunk" not in design
    given = [p for p in (tmp_path / "out" / "runs").rglob("*.json") if "gain" in p.read_text()]
    assert given and any('"gain": 1.5' in p.read_text() for p in given)


@pytest.mark.parametrize(
    "edit, key, problem",
    [
        (lambda t: "pipelnes = []\n" + t, "pipelnes", "unknown key"),
        (lambda t: t.replace('name = "complementary-goal"', "params = {}"), "pipelines[2].name", "missing"),
        (lambda t: 'loop = "half"\n' + t, "loop", "must be one of 'open', 'closed'"),
        (lambda t: t.replace("[logs]", "participants = 3\n[logs]"), "participants", "reads [logs]"),
        (lambda t: t.replace('glob = "logs/*.mcap"', 'glob = "none/*.mcap"'), "logs.glob", "finds no logs"),
        (lambda t: t.replace("0.2 }", "0.2 }\nparms = 1"), "pipelines[1].parms", "unknown key"),
    ],
)
def test_a_mistake_is_one_line_naming_the_file_and_the_key(edit, key, problem, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(edit(USER_STUDY))
    res = runner.invoke(app, ["compare", "--study", str(bad), "--out", str(tmp_path / "out")])
    line = res.output.strip()
    assert res.exit_code == 2 and "\n" not in line, res.output
    assert line.startswith(f"error: {bad}: {key}: ") and problem in line


def test_unknown_study_lists_ours_and_a_missing_file_is_named(tmp_path):
    res = runner.invoke(app, ["compare", "--study", "nope", "--out", str(tmp_path)])
    assert res.exit_code == 2 and "unknown study 'nope'" in res.output and "reaching-baselines" in res.output
    res = runner.invoke(app, ["compare", "--study", str(tmp_path / "gone.toml"), "--out", str(tmp_path)])
    assert res.exit_code == 2 and "gone.toml: no such study file" in res.output


def test_findings_and_training_are_checked():
    base = {"name": "x", "scenario": "reaching", "participants": 1, "trials": 1}
    base["pipelines"] = [{"name": "nearest-goal"}]
    with pytest.raises(StudyError, match=r"f.toml: findings\[1\].claim: needs exactly one of rank"):
        study_from_dict({**base, "findings": [{"claim": "c", "metric": "m"}]}, "f.toml")
    with pytest.raises(StudyError, match=r"f.toml: training.step: 'comanipulation' is not a spec"):
        training = {"step": "comanipulation", "participants": 1, "trials": 1}
        study_from_dict({**base, "training": training}, "f.toml")
    with pytest.raises(StudyError, match=r"f.toml: seeds: must be an integer, not true or false"):
        study_from_dict({**base, "seeds": True}, "f.toml")


def test_presets_lists_ours_and_show_prints_a_file_that_loads_back_equal(tmp_path):
    res = runner.invoke(app, ["presets"])
    assert res.exit_code == 0 and all(f"\n{n}: " in "\n" + res.output for n in OURS)
    for name in OURS:
        res = runner.invoke(app, ["presets", "--show", name])
        assert res.exit_code == 0
        (tmp_path / f"{name}.toml").write_text(res.output)
        assert load_study(tmp_path / f"{name}.toml") == get_study(name)
