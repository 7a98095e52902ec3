"""The co-manipulation preset end to end, shrunk: training, the four modes in closed loop, report."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from replay.report import build_report
from replay.study import get_study
from replay.study_run import run_study

COMANIP_MODES = tuple(get_study("comanipulation").pipeline_names())


@pytest.fixture(scope="module")
def preset_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("comanip")
    run_study("comanipulation", out, participants=2, trials=1, progress=False)
    return out


def test_training_step_trains_and_hands_over_its_models(preset_out):
    design = json.loads((preset_out / "design.json").read_text())
    assert design["training"]["participants"] == 2 and design["training"]["trials"] == 16
    assert set(design["training"]["labels"]) == {"WH", "CD", "CP"}
    train = preset_out / "train"
    for f in ("models/rf.skops", "models/rules.json", "models/rules-thesis.json", "force/models/rf.skops"):
        assert (train / f).is_file(), f
    assert set(design["training"]["cv_accuracy"]) == {"rf", "rules", "rules-thesis", "rf-force"}
    manifests = [json.loads(p.read_text()) for p in (preset_out / "runs").glob("*/manifest.json")]
    ml = [m["config"]["params"] for m in manifests if m["config"]["pipeline"] == "comanip-ml"]
    assert len(ml) == 2 and all(p["model"].endswith("rf.skops") and p["vote"] == 10 for p in ml)
    # both models handed over; the study file deploys the 30-feature one
    assert all(p["features"] == "all" and p["model_force"].endswith("force/models/rf.skops") for p in ml)
    rb = [m["config"]["params"] for m in manifests if m["config"]["pipeline"] == "comanip-rb"]
    assert all(p["variant"] == "thesis" and p["rules_thesis"].endswith("rules-thesis.json") for p in rb)
    thesis = json.loads((train / "models" / "rules-thesis.json").read_text())["thresholds"]
    assert thesis["negotiation_wh"] == 0.90 and thesis["team_wh"] == 0.95  # published, not derived


def test_every_participant_meets_the_four_modes_in_closed_loop(preset_out):
    df = pd.read_parquet(preset_out / "metrics.parquet")
    assert set(df["pipeline"]) == set(COMANIP_MODES)
    assert df.groupby("pipeline")["log_id"].nunique().to_dict() == dict.fromkeys(COMANIP_MODES, 2)
    acc = df[df["metric"] == "pattern_accuracy"].groupby("pipeline")["value"]
    counts = acc.count().to_dict()  # NaN (not applicable) for the modes without a classifier
    assert counts == {"comanip-ml": 2, "comanip-rb": 2, "comanip-passive": 0, "comanip-unyielding": 0}
    force = df[df["metric"] == "human_force"]
    assert force["value"].between(0.5, 40).all()
    design = json.loads((preset_out / "design.json").read_text())
    orders = design["condition_order"]
    assert orders["1"] != orders["2"] and all(sorted(o) == sorted(COMANIP_MODES) for o in orders.values())
    assert design["analysis"] == "rm-anova-hf"  # Huynh–Feldt where Mauchly rejects, as the thesis
    # the CP-damping share is measured beside the true CP share, for every mode
    cp = df[df["metric"].isin(["cp_damping_share", "true_cp_share"])]
    assert cp.groupby("metric")["value"].count().to_dict() == {"cp_damping_share": 8, "true_cp_share": 8}
    passive = cp[(cp["pipeline"] == "comanip-passive") & (cp["metric"] == "cp_damping_share")]
    assert (passive["value"] == 0).all()  # a robot that never classifies never brakes for CP


def test_the_report_shows_references_training_and_findings(preset_out):
    md = (preset_out / "report.md").read_text()
    assert "## Published figures beside ours" in md and "| human_force | comanip-unyielding | 8.11 |" in md
    assert "## Training: the interaction-pattern classifiers" in md and "Random forest" in md
    assert "## Published findings: reproduced here?" in md
    findings = json.loads((preset_out / "findings.json").read_text())
    assert len(findings) == 9 and {f["result"] for f in findings} <= {
        "reproduced",
        "not reproduced",
        "not checked",
    }
    assert "shrunk**: yes: 2 of 20 participants, 1 of 10 trials" in md
    before = (preset_out / "report.md").read_bytes()
    build_report(preset_out)  # from stored results only: the same page
    assert (preset_out / "report.md").read_bytes() == before
