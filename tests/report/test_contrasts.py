"""Results at a glance: contrasts against the baseline, Holm within families, recorded-only metrics."""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import stats as st

from replay.report.contrasts import arrow, contrasts, markdown, recorded_only

INFO = {
    "time": {"unit": "s", "family": "timing", "direction": "lower is better"},
    "accuracy": {"unit": "1", "family": "timing", "direction": "higher is better"},
    "path": {"unit": "m", "family": "motion", "direction": "lower is better"},
}


def _table(n: int = 10) -> pd.DataFrame:
    rng = np.random.default_rng(4)
    rows = []
    for u in range(n):
        t = 10 + rng.normal()
        acc = 0.5 + 0.1 * rng.normal()
        path = 1.0 + 0.1 * rng.normal()
        for pipe, dt, dacc in (
            ("base", 0.0, 0.0),
            ("new", -1.0 + 0.3 * rng.normal(), 0.05 + 0.02 * rng.normal()),
        ):
            for metric, value in (("time", t + dt), ("accuracy", acc + dacc), ("path", path)):
                rows.append(
                    {
                        "log_id": f"p{u}",
                        "participant": u,
                        "pipeline": pipe,
                        "seed": 0,
                        "metric": metric,
                        "value": value,
                    }
                )
    return pd.DataFrame(rows)


def test_each_metric_against_the_baseline_with_ci_test_holm_and_direction():
    df = _table()
    rows = {r["metric"]: r for r in contrasts(df, INFO, ["base", "new"], skip=recorded_only(df))}
    assert set(rows) == {"time", "accuracy"}  # path is the same for both: said elsewhere
    time = rows["time"]
    wide = df[df.metric == "time"].pivot(index="participant", columns="pipeline", values="value")
    d = (wide["new"] - wide["base"]).to_numpy()
    assert np.isclose(time["diff"], d.mean()) and time["ci_low"] < time["diff"] < time["ci_high"]
    half = st.t.ppf(0.975, len(d) - 1) * d.std(ddof=1) / np.sqrt(len(d))
    assert np.isclose(time["ci_high"] - time["diff"], half)
    assert time["better"] is True and arrow(time) == "▲ better"  # lower time is better
    assert rows["accuracy"]["better"] is True  # higher accuracy is better
    # Holm within the family "timing" (two tests): the smaller p doubled, the larger at least it
    ps = sorted([rows["time"]["p"], rows["accuracy"]["p"]])
    holm = sorted([rows["time"]["p_holm"], rows["accuracy"]["p_holm"]])
    assert np.isclose(holm[0], min(1.0, 2 * ps[0])) and np.isclose(holm[1], max(holm[0], ps[1]))
    if time["test"] == "paired t":
        assert time["statistic"].startswith("t(9) = -")  # new minus baseline: faster is negative


def test_recorded_only_needs_every_trial_equal_across_pipelines():
    df = _table()
    assert recorded_only(df) == ["path"]
    changed = df.copy()
    changed.loc[
        (changed.metric == "path") & (changed.pipeline == "new") & (changed.log_id == "p3"), "value"
    ] += 1e-9
    assert recorded_only(changed) == []


def test_too_few_units_and_identical_values_say_why():
    df = _table(2)
    (row,) = [r for r in contrasts(df, INFO, ["base", "new"]) if r["metric"] == "time"]
    assert row["test"] == "none" and "too few" in row["why"] and np.isnan(row["p_holm"])
    same = _table()
    same = same[same.metric == "path"]
    (row,) = contrasts(same, INFO, ["base", "new"])
    assert row["why"] == "identical values" and row["better"] is None and arrow(row) == "="


def test_the_markdown_table_has_a_row_per_contrast():
    df = _table()
    lines = markdown(contrasts(df, INFO, ["base", "new"]))
    assert lines[0] == "## Results at a glance" and len([ln for ln in lines if ln.startswith("| time")]) == 1
    assert sum(ln.startswith("| ") and "|---" not in ln for ln in lines) == 1 + 3
