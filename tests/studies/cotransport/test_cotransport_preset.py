"""The co-transport preset end to end, tiny: demonstrations, three policies trained, open loop on
the held-out demonstrations, closed loop over the trial plans, report."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from replay.report import build_report
from replay.studies.cotransport.training import (
    CONFIG_ENV,
    HOLD,
    PRESET_STEPS,
    STEPS_ENV,
    hold_sentence,
    ordering_checks,
    steps_and_config,
)
from replay.study import get_study
from replay.study_run import run_study

COTRANSPORT = tuple(get_study("cotransport").pipeline_names())
TRAINED = ("act", "act-force", "afc")  # the three models; afc-ens runs AFC's, the baselines none

TINY = {"width": 16, "heads": 2, "ff": 32, "enc_layers": 1, "dec_layers": 1, "cvae_layers": 1}
TINY |= {"latent": 8, "force_proj": 16, "force_out": 16}
STEPS = 3


@pytest.fixture(scope="module")
def preset_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("cotransport")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv(STEPS_ENV, str(STEPS))
        mp.setenv(CONFIG_ENV, json.dumps(TINY))
        run_study("cotransport", out, participants=1, trials=2, progress=False)
    return out


def test_the_preset_is_the_studys_design():
    p = get_study("cotransport")
    assert (p.participants, p.trials, p.training.participants, p.training.trials) == (4, 18, 4, 25)
    assert p.pipeline_names() == ["act", "act-force", "afc", "afc-ens", "ct-hold", "ct-admittance"]
    assert p.closed_loop and p.condition == "plan"
    assert p.sensitivity is not None and len(p.sensitivity.settings()) == 9
    assert p.first_trial == 101 and p.training.step == "replay.studies.cotransport.training:train_cotransport"
    refs = {r["pipeline"]: r["published"] for r in p.references if r["metric"] == "ct_collab_ratio"}
    assert refs == {"afc": 75.43, "act-force": 64.32, "act": 62.76}


def test_steps_and_config_come_from_the_environment(monkeypatch):
    monkeypatch.delenv(STEPS_ENV, raising=False)
    monkeypatch.delenv(CONFIG_ENV, raising=False)
    assert steps_and_config() == (PRESET_STEPS, {})
    monkeypatch.setenv(STEPS_ENV, "7")
    monkeypatch.setenv(CONFIG_ENV, '{"width": 16}')
    assert steps_and_config() == (7, {"width": 16})
    monkeypatch.setenv(CONFIG_ENV, "[16]")
    with pytest.raises(ValueError, match="JSON object"):
        steps_and_config()


def test_ordering_checks_say_what_is_reproduced():
    pooled = {
        "act": {"error_mean": 0.02},
        "act-force": {"error_mean": 0.03},
        "afc": {"error_mean": 0.01},
        HOLD: {"error_mean": 0.025},
    }
    got = {c["claim"]: c["result"] for c in ordering_checks(pooled)}
    assert got["AFC has the lowest instantaneous error"] == "reproduced"
    assert got["ACT_force's error is below ACT's"] == "not reproduced"
    assert len(got) == 2
    assert hold_sentence(pooled).endswith("ACT, AFC beat it.")
    pooled["afc"]["error_mean"] = float("nan")
    assert {c["result"] for c in ordering_checks(pooled)} == {"not checked"}


def test_training_shrinks_with_the_preset_and_hands_over_three_models(preset_out):
    design = json.loads((preset_out / "design.json").read_text())
    tr = design["training"]
    # 1 of 4 participants -> 2 training participants; 2 of 18 trials -> 16 demonstrations each
    assert (tr["participants"], tr["trials"], tr["steps"]) == (2, 16, STEPS)
    assert (tr["train_demos"], tr["test_demos"]) == (26, 6)  # trials 5, 10, 15 held out
    assert tr["overrides"] == TINY and set(tr["models"]) == set(TRAINED)
    for model in ("act", "act_force", "afc"):
        assert (preset_out / "train" / "models" / f"{model}.pt").is_file()
    manifests = [json.loads(p.read_text()) for p in (preset_out / "runs").glob("*/manifest.json")]
    params = {m["config"]["pipeline"]: m["config"]["params"].get("model", "") for m in manifests}
    assert {k: v.rsplit("/", 1)[-1] for k, v in params.items()} == {
        "act": "act.pt",
        "act-force": "act_force.pt",
        "afc": "afc.pt",
        "afc-ens": "afc.pt",  # the same model, ensembling on
        "ct-hold": "",
        "ct-admittance": "",
    }


def test_open_loop_on_the_held_out_demonstrations(preset_out):
    result = json.loads((preset_out / "train" / "openloop.json").read_text())
    assert [d["log_id"] for d in result["per_demo"]] == [
        f"cotransport-p{p:02d}-t{t:03d}" for p in (1, 2) for t in (5, 10, 15)
    ]
    for name in (*TRAINED, "afc-ens", "ct-admittance", HOLD):
        s = result["pooled"][name]
        # a 3-step model's far chunk steps are noise over a decimetre-wide range, and ensembling
        # averages them in: only the executed-frames models are bounded tightly
        bound = 30.0 if name == "afc-ens" else 3.0
        assert 0 < s["error_mean"] < bound and s["error_sd"] >= 0 and s["error_range"] >= 0, name
        assert s["steps"] > 6 * 100  # every tick but the first chunk's of six demonstrations
    # the constant chunk errs by at most how far the grasp point moves in ten ticks
    assert result["pooled"][HOLD]["error_mean"] < 0.05
    # the known admittance needs no training; on the same cadence it errs as the constant chunk
    # does, give or take what the held force predicts of the next ten ticks
    adm = result["pooled"]["ct-admittance"]["error_mean"]
    assert adm < 0.05 and adm != result["pooled"][HOLD]["error_mean"]


def test_the_constant_chunk_holds_the_pose_of_each_replan():
    from replay.log import POSE_COLUMNS, Log, Stream
    from replay.run import Run, RunConfig
    from replay.studies.cotransport.training import hold_errors

    t = np.arange(0, 2_000_000_001, 20_000_000, dtype=np.int64)  # 2 s of 50 Hz ticks
    x = 0.1 * t / 1e9  # the grasp point moves along x at 0.1 m/s: 2 mm a tick
    ee = Stream("robot/ee_pose", t, np.c_[x, 0 * x, 0 * x, 0 * x, 0 * x, 0 * x, 1 + 0 * x], POSE_COLUMNS)
    target = np.c_[x, 0 * x, 0 * x]
    target[:3] = np.nan  # the policy's first target comes at tick 3
    out = Log.from_streams([Stream("command/target", t, target, ("x", "y", "z"))])
    run = Run(RunConfig("afc", 0, 50.0, "open", {"execute": 10}), out, Log.from_streams([ee]))
    e = hold_errors(run)
    # re-plans at ticks 3, 13, 23...: the target held there, compared with the pose one tick on
    # errs 1, 2, ..., 10 ticks of motion, then again from 1
    want = 0.002 * (np.arange(len(t) - 1 - 3) % 10 + 1)
    np.testing.assert_allclose(e, want, atol=1e-12)


def test_closed_loop_over_the_trial_plans(preset_out):
    df = pd.read_parquet(preset_out / "metrics.parquet")
    assert set(df["pipeline"]) == set(COTRANSPORT)
    assert sorted(df["log_id"].unique()) == ["cotransport-p01-t101", "cotransport-p01-t102"]
    ratio = df[df.metric == "ct_collab_ratio"]["value"]
    assert len(ratio) == 2 * len(COTRANSPORT) and ratio.between(0, 100).all()
    assert df[df.metric == "ct_position_error"]["value"].isna().all()  # open loop only
    assert df[df.metric == "human_force"]["value"].between(0.1, 100).all()
    assert (df[df.metric == "task_completion_time"]["value"] > 0).all()


def test_the_report_has_the_open_loop_section_and_the_references(preset_out):
    md = (preset_out / "report.md").read_text()
    assert "## Open loop on the held-out demonstrations" in md
    section = md.split("## Open loop on the held-out demonstrations", 1)[1]
    assert "| AFC | afc |" in section and "0.0103" in section and f"| {HOLD} (reference) |" in section
    for pipe, v in (("afc", "75.43"), ("act-force", "64.32"), ("act", "62.76")):
        assert f"| ct_collab_ratio | {pipe} | {v} |" in md
    assert "## Published findings: reproduced here?" in md
    findings = json.loads((preset_out / "findings.json").read_text())
    assert len(findings) == 3 and all(f["result"] in ("reproduced", "not reproduced") for f in findings)
    assert "shrunk**: yes: 1 of 4 participants, 2 of 18 trials" in md
    before = (preset_out / "report.md").read_bytes()
    build_report(preset_out)
    assert (preset_out / "report.md").read_bytes() == before
    ours = json.loads((preset_out / "design.json").read_text())["open_loop"]
    assert all(math.isfinite(ours[n]["error_mean"]) for n in TRAINED) and np.isfinite(ours[HOLD]["slope"])


def test_bench_section_measures_latency_and_closed_loop_speed(tmp_path, monkeypatch):
    from replay.studies.cotransport.bench import cotransport_benchmark, summary_lines

    monkeypatch.setenv(CONFIG_ENV, json.dumps(TINY))
    r = cotransport_benchmark(tmp_path, predictions=8, trials=1, train_steps=1, progress=False)
    assert set(r["models"]) == set(TRAINED) and r["config"]["width"] == TINY["width"]
    for m in r["models"].values():
        lat, cl = m["latency"], m["closed_loop"]
        assert 0 < lat["q1_ms"] <= lat["median_ms"] <= lat["q3_ms"]
        assert lat["iqr_ms"] == pytest.approx(lat["q3_ms"] - lat["q1_ms"], abs=0.011)
        assert cl["simulated_s"] > 1 and cl["x_realtime"] > 0
    assert len(summary_lines(r)) == 4 and "chunk" in summary_lines(r)[1]
