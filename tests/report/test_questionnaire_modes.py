"""Questionnaires across the co-manipulation study's four modes: Friedman and Tukey–Kramer on ranks."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from replay.report.questionnaire import BUILT_IN, load_answers, load_scales, markdown, summarise_answers

SCALES = Path(__file__).parents[2] / "fixtures" / "comanipulation_survey.toml"
MODES = ("comanip-ml", "comanip-passive", "comanip-rb", "comanip-unyielding")
TLX = ("mental", "physical", "temporal", "performance", "effort", "frustration")


def answers_csv(path: Path, n: int = 8) -> Path:
    """n participants answer the TLX after each mode; the unyielding robot is the most demanding
    for every participant, the rule-based one the least (physical demand 20 points apart)."""
    rng = np.random.default_rng(5)
    level = {"comanip-rb": 20.0, "comanip-ml": 35.0, "comanip-passive": 40.0, "comanip-unyielding": 70.0}
    rows = []
    for p in range(1, n + 1):
        for m in MODES:
            for item in TLX:
                rows.append((f"P{p}", m, item, float(np.clip(level[m] + rng.normal(0, 4), 0, 100))))
    pd.DataFrame(rows, columns=["participant", "condition", "item", "score"]).to_csv(path, index=False)
    return path


def test_four_modes_get_friedman_and_tukey_kramer_on_ranks(tmp_path):
    answers = load_answers(answers_csv(tmp_path / "answers.csv"))
    scales = list(BUILT_IN.values()) + load_scales(SCALES)
    s = summarise_answers(answers, scales)
    assert s["conditions"] == list(MODES)
    raw = s["scales"]["nasa_tlx_raw"]["test"]
    assert raw["test"] == "Friedman" and raw["n"] == 8 and raw["stars"] == "***"
    pairs = {(r["a"], r["b"]): r for r in raw["posthoc"]}
    assert len(pairs) == 6
    # every participant ranks unyielding 4th and rb 1st: mean ranks 4 and 1, the pair significant
    worst = pairs[("comanip-rb", "comanip-unyielding")]
    assert worst["mean_rank_a"] == 1.0 and worst["mean_rank_b"] == 4.0 and worst["p"] < 0.001
    assert pairs[("comanip-ml", "comanip-passive")]["p"] > 0.05  # 1 and 2 ranks apart at most
    assert s["scales"]["tlx_physical"]["test"]["test"] == "Friedman"  # one subscale on its own
    assert "comanip_mode_items" not in s["scales"]  # no answers to those items: left out
    md = "\n".join(markdown(s))
    assert "Tukey–Kramer on ranks" in md and "χ²(3)" in md


def test_too_few_complete_participants_give_no_test(tmp_path):
    answers = load_answers(answers_csv(tmp_path / "answers.csv", n=2))
    s = summarise_answers(answers, list(BUILT_IN.values()))
    assert s["scales"]["nasa_tlx_raw"]["test"] is None


def test_the_compare_report_shows_the_questionnaire(tmp_path):
    """``attach_questionnaire`` stores the answers and the scales file; the report's section reads them."""
    from replay.report.compare import _questionnaire, attach_questionnaire

    out = tmp_path / "cmp"
    out.mkdir()
    attach_questionnaire(out, answers_csv(tmp_path / "answers.csv"), SCALES)
    lines = _questionnaire(out)
    assert lines is not None and any("tlx_effort" in line for line in lines)
    assert (out / "questionnaire_summary.json").is_file()
    with pytest.raises(ValueError, match="column 'score'"):
        bad = tmp_path / "bad.csv"
        bad.write_text("participant,condition,item\nP1,comanip-ml,mental\n")
        attach_questionnaire(out, bad)
