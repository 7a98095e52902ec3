"""A study's sensitivity grid: every finding re-checked across settings of the simulated partner,
through the command line as a user runs it; the analysis unit; the partner knobs of a scenario."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from replay.cli import app
from replay.report import findings
from replay.scenarios import get_scenario, synthesize_logs
from replay.study import StudyError, study_from_dict

runner = CliRunner()

STUDY = """\
name = "reaching-sensitivity"
scenario = "reaching"
loop = "closed"
participants = 2
trials = 1
metrics = ["task_completion_time", "min_hand_robot_distance"]

[[pipelines]]
name = "nearest-goal"

[[pipelines]]
name = "complementary-goal"

[[findings]]
claim = "the complementary robot keeps further from the hand"
metric = "min_hand_robot_distance"
pipeline = "complementary-goal"
above = "nearest-goal"

[[findings]]
claim = "the nearest-goal robot takes longer"
metric = "task_completion_time"
pipeline = "nearest-goal"
above = "complementary-goal"

[sensitivity]
participants = 1
partner = { speed = [0.5, 4.0] }
"""


def _compare(*args: str):
    res = runner.invoke(app, ["compare", *args])
    assert res.exit_code == 0, res.output
    return res


def test_the_grid_reruns_the_comparison_per_partner_setting_and_counts_where_findings_hold(tmp_path):
    (tmp_path / "s.toml").write_text(STUDY)
    _compare("--study", str(tmp_path / "s.toml"), "--out", str(tmp_path / "out"))
    grid = json.loads((tmp_path / "out" / "sensitivity.json").read_text())
    assert [s["partner"] for s in grid["settings"]] == [{"speed": 0.5}, {"speed": 4.0}]
    assert (grid["participants"], grid["trials"]) == (1, 1)
    # the knob reaches the synthesised logs and the closed loop: the two settings' numbers differ
    from replay.readers import open_log

    logs = sorted((tmp_path / "out" / "sensitivity" / "S1" / "logs").glob("*.mcap"))
    assert len(logs) == 1 and open_log(logs[0]).metadata["partner"] == {"speed": 0.5}
    details = [[f["detail"] for f in s["findings"]] for s in grid["settings"]]
    assert details[0] != details[1]
    # the main design's logs carry no partner: they are the study's own
    main = sorted((tmp_path / "out" / "logs").glob("*.mcap"))
    assert len(main) == 2 and "partner" not in open_log(main[0]).metadata
    checked = json.loads((tmp_path / "out" / "findings.json").read_text())
    for f, i in zip(checked, range(2), strict=True):
        results = [s["findings"][i]["result"] for s in grid["settings"]]
        holds = results.count("reproduced")
        assert f["sensitivity"]["holds"] == holds and f["sensitivity"]["of"] == 2
        assert f["sensitivity"]["verdict"] == findings.verdict(holds, 2)
    md = (tmp_path / "out" / "report.md").read_text()
    assert "## Sensitivity to the simulated partner" in md and "- S2: speed 4" in md


def test_a_shrunk_design_skips_the_grid_unless_asked_and_says_so(tmp_path):
    (tmp_path / "s.toml").write_text(STUDY)
    _compare("--study", str(tmp_path / "s.toml"), "--participants", "1", "--out", str(tmp_path / "a"))
    assert not (tmp_path / "a" / "sensitivity.json").exists()
    assert "Not run: the design was shrunk" in (tmp_path / "a" / "report.md").read_text()
    checked = json.loads((tmp_path / "a" / "findings.json").read_text())
    assert all("sensitivity" not in f for f in checked)
    args = ("--study", str(tmp_path / "s.toml"), "--participants", "1", "--sensitivity")
    _compare(*args, "--out", str(tmp_path / "b"))
    assert len(json.loads((tmp_path / "b" / "sensitivity.json").read_text())["settings"]) == 2


def test_a_knob_the_scenario_lacks_is_one_line_naming_the_key_before_any_work(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(STUDY.replace("{ speed =", "{ sped ="))
    res = runner.invoke(app, ["compare", "--study", str(bad), "--out", str(tmp_path / "out")])
    line = res.output.strip()
    assert res.exit_code == 2 and "\n" not in line, res.output
    assert line.startswith(f"error: {bad}: sensitivity.partner.sped: ") and "speed, yield_distance" in line
    assert not (tmp_path / "out" / "logs").exists()


@pytest.mark.parametrize(
    "table, key, problem",
    [
        ({"partner": {}}, "sensitivity.partner", "is empty"),
        ({"partner": {"speed": []}}, "sensitivity.partner.speed", "non-empty array"),
        ({"partner": {"speed": [1, "fast"]}}, r"sensitivity.partner.speed\[2\]", "must be a number"),
        ({"partner": {"speed": [1, 1.0]}}, "sensitivity.partner.speed", "lists a value twice"),
        ({"partner": {"speed": [1]}, "trails": 2}, "sensitivity.trails", "unknown key"),
        ({"trials": 2}, "sensitivity.partner", "missing"),
    ],
)
def test_a_bad_grid_is_named(table, key, problem):
    base = {"name": "x", "scenario": "reaching", "participants": 1, "trials": 1}
    base["pipelines"] = [{"name": "nearest-goal"}]
    base["findings"] = [{"claim": "c", "metric": "m", "significant": True}]
    with pytest.raises(StudyError, match=rf"f.toml: {key}: .*{problem}"):
        study_from_dict({**base, "sensitivity": table}, "f.toml")


def test_the_grid_is_every_combination_in_the_files_order():
    base = {"name": "x", "scenario": "reaching", "participants": 1, "trials": 1}
    base["pipelines"] = [{"name": "nearest-goal"}]
    base["findings"] = [{"claim": "c", "metric": "m", "significant": True}]
    s = study_from_dict({**base, "sensitivity": {"partner": {"speed": [0.5, 2], "yield_distance": [1, 3]}}})
    assert s.sensitivity is not None
    assert s.sensitivity.settings() == [
        {"speed": 0.5, "yield_distance": 1.0},
        {"speed": 0.5, "yield_distance": 3.0},
        {"speed": 2.0, "yield_distance": 1.0},
        {"speed": 2.0, "yield_distance": 3.0},
    ]


def test_verdicts_call_a_finding_that_holds_once_fragile():
    checked = [{"claim": "a", "result": "reproduced"}, {"claim": "b", "result": "not reproduced"}]
    results = [
        ("reproduced", "not reproduced"),
        ("not reproduced", "not reproduced"),
        ("reproduced", "not checked"),
    ]
    grid = {
        "participants": 1,
        "trials": 1,
        "settings": [
            {
                "label": f"k {j}",
                "findings": [{"claim": c, "result": r} for c, r in zip("ab", rs, strict=True)],
            }
            for j, rs in enumerate(results)
        ],
    }
    out = findings.with_sensitivity(checked, grid)
    assert out[0]["sensitivity"] == {"holds": 2, "of": 3, "verdict": "holds in 2 of 3", "fragile": False}
    assert out[1]["sensitivity"]["verdict"] == "holds in none of 2" and not out[1]["sensitivity"]["fragile"]
    once = findings.with_sensitivity(checked[:1], {**grid, "settings": grid["settings"][:2]})
    assert (
        once[0]["sensitivity"]["fragile"] and once[0]["sensitivity"]["verdict"] == "fragile: holds in 1 of 2"
    )
    md = "\n".join(findings.sensitivity_markdown(out, grid))
    assert "| a | reproduced | ✓ | ✗ | ✓ | holds in 2 of 3 |" in md
    assert "| b | not reproduced | ✗ | ✗ | – | holds in none of 2 |" in md


def test_the_reaching_knobs_change_the_person_and_an_unknown_knob_is_named():
    default = next(synthesize_logs("reaching", 1, 1))
    slow = next(synthesize_logs("reaching", 1, 1, partner={"speed": 0.5}))
    assert slow.metadata["partner"] == {"speed": 0.5} and "partner" not in default.metadata
    span = [log.streams["hand/pose"].t_ns[-1] - log.streams["hand/pose"].t_ns[0] for log in (default, slow)]
    assert span[1] > span[0]  # a slower reach lasts longer
    with pytest.raises(ValueError, match="no partner knob 'tempo'.*speed, yield_distance"):
        next(synthesize_logs("reaching", 1, 1, partner={"tempo": 2.0}))
    assert set(get_scenario("reaching").partner) == {"speed", "yield_distance"}


def test_a_grid_without_findings_or_over_the_users_own_logs_is_refused():
    base = {"name": "x", "scenario": "reaching", "participants": 1, "trials": 1}
    base["pipelines"] = [{"name": "nearest-goal"}]
    grid = {"partner": {"speed": [1.0]}}
    with pytest.raises(StudyError, match=r"sensitivity.partner: re-checks the study's \[\[findings\]\]"):
        study_from_dict({**base, "sensitivity": grid}, "f.toml")
    own = {"name": "x", "logs": {"glob": "*.mcap"}, "pipelines": base["pipelines"], "sensitivity": grid}
    with pytest.raises(StudyError, match=r"sensitivity.partner: varies simulated partners"):
        study_from_dict(own, "f.toml")


def test_trial_rows_are_the_paired_units_when_the_study_says_so(tmp_path):
    (tmp_path / "s.toml").write_text(
        STUDY.split("[[findings]]")[0].replace("trials = 1", "trials = 2") + '[analysis]\nunit = "trial"\n'
    )
    _compare("--study", str(tmp_path / "s.toml"), "--out", str(tmp_path / "out"))
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["unit"] == "log_id"
    assert {c["n"] for c in summary["metrics"]["task_completion_time"]["cells"]} == {4}
    design = json.loads((tmp_path / "out" / "design.json").read_text())
    assert design["unit"] == "trial"


def test_a_pooled_finding_tests_every_run_of_the_pipelines_by_welch():
    import pandas as pd
    from scipy import stats as st

    rng = np.random.default_rng(3)
    robot, human = rng.normal(60, 10, 30), rng.normal(10, 8, 30)
    rows = [
        {"pipeline": ("a", "b")[i % 2], "metric": m, "value": v}
        for m, vals in (("robot_idle_pct", robot), ("human_idle_pct", human))
        for i, v in enumerate(vals)
    ]
    finding = {"claim": "robots idle more", "metric": "robot_idle_pct", "above_metric": "human_idle_pct"}
    finding |= {"pipelines": ["a", "b"], "pooled": True}
    got = findings.check(finding, {"metrics": {}}, pd.DataFrame(rows))
    df = st.ttest_ind(robot, human, equal_var=False).df
    assert (
        got["result"] == "reproduced"
        and f"Welch t({df:.2f})" in got["detail"]
        and "30 and 30 runs" in got["detail"]
    )
    flipped = findings.check(
        {**finding, "metric": "human_idle_pct", "above_metric": "robot_idle_pct"}, {}, pd.DataFrame(rows)
    )
    assert flipped["result"] == "not reproduced"
    assert findings.check(finding, {}, None)["result"] == "not checked"
    with pytest.raises(StudyError, match=r"findings\[1\].pooled: must be true or false"):
        base = {"name": "x", "scenario": "reaching", "participants": 1, "trials": 1}
        study_from_dict(
            {**base, "pipelines": [{"name": "a"}], "findings": [{**finding, "pooled": 1}]}, "f.toml"
        )
