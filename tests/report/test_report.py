"""Comparison reports: the paired design, stored results, statistics and self-contained pages."""

from __future__ import annotations

import json

import pandas as pd
import pytest
from typer.testing import CliRunner

from replay.cli import app
from replay.readers.writers import write_log
from replay.report import build_report, run_comparison
from replay.scenarios import synthesize_logs
from replay.study_run import run_study

runner = CliRunner()
PIPES = ["nearest-goal", "complementary-goal"]


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("logs")
    paths = []
    for log in synthesize_logs("reaching", participants=4, trials=2, seed=1):
        p = d / f"{log.metadata['log_id']}.mcap"
        write_log(log, p, "mcap")
        paths.append(p)
    return paths


@pytest.fixture(scope="module")
def compared(logs, tmp_path_factory):
    out = tmp_path_factory.mktemp("cmp")
    run_comparison(logs, PIPES, out, seeds=2, design={"scenario": "reaching"}, progress=False)
    return out


def test_every_log_meets_every_pipeline_and_seed(compared, logs):
    df = pd.read_parquet(compared / "metrics.parquet")
    per_run = df.groupby(["log_id", "pipeline", "seed"]).size()
    assert len(per_run) == len(logs) * len(PIPES) * 2
    assert list(df.columns[:10]) == [
        "log_id",
        "scenario",
        "participant",
        "trial",
        "condition",
        "pipeline",
        "seed",
        "metric",
        "value",
        "unit",
    ]
    assert (df["scenario"] == "reaching").all()


def test_the_statistics_find_the_conflict_difference(compared):
    summary = json.loads((compared / "summary.json").read_text())
    assert summary["unit"] == "participant"
    conflict = summary["metrics"]["conflict_fraction"]
    means = {c["pipeline"]: c["mean"] for c in conflict["cells"]}
    assert means["complementary-goal"] < 0.2 < 0.75 < means["nearest-goal"]
    assert conflict["test"]["test"] in ("paired t", "Wilcoxon")
    assert all(c["n"] == 4 for c in conflict["cells"])  # four participants, each counted once
    # the hand's motion is the log's own: the same under both pipelines, so no test is run
    assert summary["metrics"]["hand_path_length"]["test"]["test"] == "none"
    # no robot pose in these logs: proximity metrics are not applicable and left out
    assert "min_hand_robot_distance" not in summary["metrics"]


def test_html_is_self_contained_and_markdown_links_figures(compared):
    page = (compared / "report.html").read_text()
    assert page.count("data:image/png;base64,") >= 3 and "src='figures/" not in page
    md = (compared / "report.md").read_text()
    assert "## intent" in md and "(figures/conflict_fraction-bar.png)" in md
    assert (compared / "figures" / "conflict_fraction-bar.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "## Provenance" in md and "reaching-p01-t001.mcap" in md  # the inputs, with their hashes
    assert "[reaching-p01-t001-nearest-goal.rrd](rrd/reaching-p01-t001-nearest-goal.rrd)" in md
    assert (compared / "rrd" / "reaching-p01-t001-complementary-goal.rrd").stat().st_size > 1000


def test_report_rebuilds_identically_from_stored_results(compared):
    before = {
        p.name: p.read_bytes()
        for p in (compared / "report.md", compared / "report.html", compared / "summary.json")
    }
    res = runner.invoke(app, ["report", str(compared)])
    assert res.exit_code == 0, res.output
    after = {
        p.name: p.read_bytes()
        for p in (compared / "report.md", compared / "report.html", compared / "summary.json")
    }
    assert before == after


def test_report_of_a_directory_without_results_is_a_clear_error(tmp_path):
    res = runner.invoke(app, ["report", str(tmp_path)])
    assert res.exit_code == 2 and "no metrics.parquet" in res.output


def test_preset_shrunk_says_so(tmp_path):
    md, _ = run_study("reaching-baselines", tmp_path, participants=3, trials=1, progress=False)
    text = md.read_text()
    assert "shrunk**: yes: 3 of 8 participants, 1 of 5 trials" in text
    design = json.loads((tmp_path / "design.json").read_text())
    assert design["preset"] == "reaching-baselines" and len(design["provenance"]["inputs"]) == 3
    with pytest.raises(ValueError, match="only shrink"):
        run_study("reaching-baselines", tmp_path / "x", participants=99)


def test_closed_loop_comparison_differs_between_pipelines(logs, tmp_path):
    run_comparison(logs[:6], PIPES, tmp_path, closed_loop=True, progress=False)
    df = pd.read_parquet(tmp_path / "metrics.parquet")
    robot = df[df["metric"] == "robot_path_length"].groupby("pipeline")["value"].mean()
    assert robot.notna().all() and robot["nearest-goal"] != robot["complementary-goal"]


def test_compare_cli_and_presets_list(tmp_path, logs):
    res = runner.invoke(
        app,
        [
            "compare",
            "--logs",
            str(logs[0].parent),
            "--pipelines",
            "nearest-goal,nope",
            "--out",
            str(tmp_path),
        ],
    )
    assert res.exit_code == 2 and "unknown pipeline 'nope'" in res.output
    res = runner.invoke(app, ["presets"])
    assert "reaching-baselines:" in res.output


def test_questionnaire_scales_reverse_coding_and_paired_test(compared, tmp_path):
    import shutil

    out = tmp_path / "q"
    shutil.copytree(compared, out)
    rows = ["participant,condition,item,score"]
    rng = __import__("numpy").random.default_rng(0)
    for p in range(1, 9):
        for cond, base in (("nearest-goal", 3), ("complementary-goal", 6)):
            for item in ("t1", "t2"):
                rows.append(f"{p},{cond},{item},{base + int(rng.integers(0, 2))}")
            rows.append(f"{p},{cond},t3,{8 - base}")  # a reversed item: low when trust is high
            rows.append(f"{p},{cond},reliable,{base}")
    (tmp_path / "answers.csv").write_text("\n".join(rows) + "\n")
    (tmp_path / "scales.toml").write_text(
        '[scale.trust]\nitems = ["t1", "t2", "t3"]\nreverse = ["t3"]\nmin = 1\nmax = 7\n'
    )
    from replay.report.compare import attach_questionnaire

    attach_questionnaire(out, tmp_path / "answers.csv", tmp_path / "scales.toml")
    build_report(out)
    q = json.loads((out / "questionnaire_summary.json").read_text())
    trust = q["scales"]["trust"]
    means = {c["pipeline"]: c["mean"] for c in trust["cells"]}
    # reverse-coded t3 is 8 - (8 - base) = base: the scale's mean is the base plus the items' noise
    assert 3 <= means["nearest-goal"] < 4 and 6 <= means["complementary-goal"] < 7
    assert trust["reversed"] == ["t3"] and trust["test"]["stars"] in ("*", "**", "***")
    assert q["scales"]["rosas_competence"]["test"]["report"] == "every difference is 3"
    assert q["scales"]["rosas_competence"]["items"] == ["reliable"]
    md = (out / "report.md").read_text()
    assert "## Questionnaires" in md and "| trust | 3 (1 reversed)" in md
    assert "<h2>Questionnaires</h2>" in (out / "report.html").read_text()


def test_bad_questionnaire_is_a_clear_error(tmp_path):
    (tmp_path / "a.csv").write_text("participant,condition,item,score\n1,A,x,3\n1,B,x,high\n")
    res = runner.invoke(
        app,
        [
            "compare",
            "--preset",
            "reaching-baselines",
            "--out",
            str(tmp_path / "o"),
            "--questionnaire",
            str(tmp_path / "a.csv"),
        ],
    )
    assert res.exit_code == 2 and "row 3, column score: not a number: 'high'" in res.output


def test_three_pipelines_get_an_omnibus_test_and_post_hoc_pairs():
    import numpy as np

    from replay.report.summary import test_between

    rng = np.random.default_rng(0)
    rows = [
        {"metric": "m", "pipeline": p, "unit": str(u), "value": mu + rng.normal(0, 0.3)}
        for u in range(10)
        for p, mu in (("a", 1.0), ("b", 2.0), ("c", 2.1))
    ]
    agg = pd.DataFrame(rows)
    res = test_between(agg, "m", ["a", "b", "c"], "rm-anova")
    assert res["test"] == "RmAnova" and "the study's analysis" in res["why"]
    pairs = {(r["a"], r["b"]): r["p"] for r in res["posthoc"]}
    assert set(pairs) == {("a", "b"), ("a", "c"), ("b", "c")}
    assert pairs[("a", "b")] < 0.001 and pairs[("b", "c")] > 0.05  # b and c are 0.1 apart, σ = 0.3
    assert "Tukey HSD: a–b p < .001 ***" in res["report"]
    skewed = agg.assign(value=np.exp(agg["value"] * 3) * (agg["unit"] == "0").map({True: 50, False: 1}))
    auto = test_between(skewed, "m", ["a", "b", "c"])
    assert auto["test"] == "Friedman" and auto["report"].count("–") == 3 and "Nemenyi" in auto["report"]


def test_a_metric_that_never_varies_gets_no_figures(compared, tmp_path):
    import shutil

    d = tmp_path / "copy"
    shutil.copytree(compared, d)
    df = pd.read_parquet(d / "metrics.parquet")
    df.loc[df["metric"] == "hand_path_length", "value"] = 0.0  # the same in every trial
    df.to_parquet(d / "metrics.parquet", index=False)
    shutil.rmtree(d / "figures")
    build_report(d)
    figs = {p.name for p in (d / "figures").iterdir()}
    assert not any(f.startswith("hand_path_length-") for f in figs)
    assert "conflict_fraction-bar.png" in figs  # a varying metric keeps its three
    md = (d / "report.md").read_text()
    # the same for both pipelines in every trial, too: said once, in the recorded table (issue #19)
    recorded = md.split("## Recorded, the same for every pipeline")[1].split("\n## ")[0]
    assert "| hand_path_length |" in recorded


def test_one_trial_per_participant_draws_no_distribution_beside_the_paired_figure(compared, tmp_path):
    import shutil

    d = tmp_path / "copy"
    shutil.copytree(compared, d)
    df = pd.read_parquet(d / "metrics.parquet")
    # keep one trial and one seed per participant and pipeline
    first = df.groupby("participant")["trial"].transform("min")
    df[(df["seed"] == 0) & (df["trial"] == first)].to_parquet(d / "metrics.parquet", index=False)
    shutil.rmtree(d / "figures")
    build_report(d)
    figs = {p.name for p in (d / "figures").iterdir()}
    assert {"conflict_fraction-bar.png", "conflict_fraction-paired.png"} <= figs
    assert not any(f.endswith("-dist.png") for f in figs)
    md = (d / "report.md").read_text()
    assert (
        "(conflict_fraction: one trial per participant and pipeline; the paired figure shows every trial)"
        in md
    )
    # with two trials each (the fixture), the distribution is drawn
    assert (compared / "figures" / "conflict_fraction-dist.png").is_file()
