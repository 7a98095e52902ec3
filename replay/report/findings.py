"""Published findings, checked against our results: which does a synthetic study reproduce?

A preset lists the study's qualitative findings as data, so that a report rebuilt from stored
results checks them again. Each finding is a dict with a ``claim`` (the sentence shown) and
one of these forms, all on the per-pipeline means of the report's summary:

- ``{"metric": M, "pipeline": P, "rank": "highest" | "lowest"}``: P's mean of M is the largest
  (smallest) of all pipelines';
- ``{"metric": M, "pipeline": P, "below": Q}`` (or ``"above"``): P's mean of M is smaller
  (larger) than Q's;
- ``{"metric": M, "above_metric": N, "pipelines": [P, ...]}``: for each P, its mean of M is
  larger than its mean of N; with ``"pooled": True``, every run of the pipelines pooled, M's values
  are above N's by Welch's t-test at .05 (a study's main effect of agent: the robot's idle time
  against the person's over all runs), which needs the runs' long table (``values``);
- ``{"metric": M, "significant": True | False}``: the report's test between the pipelines on M
  is (is not) significant at .05 (its stars; a missing or degenerate test is "not checked").

A finding whose numbers are missing (a metric not computed, a pipeline not run) is reported as
"not checked", never as reproduced.

A study's sensitivity grid (``[sensitivity]`` in its file, ``replay.study_run.run_sensitivity``)
re-checks every finding at each setting of the simulated partner; :func:`with_sensitivity` adds to
each finding how many settings it holds in ("holds in k of n"), and a finding that holds in only
one of several settings is called fragile.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd


def _means(summary: dict[str, Any], metric: str) -> dict[str, float]:
    cells = summary.get("metrics", {}).get(metric, {}).get("cells", [])
    return {c["pipeline"]: c["mean"] for c in cells if c.get("mean") is not None and math.isfinite(c["mean"])}


def _fmt(v: float) -> str:
    return f"{v:.4g}"


def check(
    finding: dict[str, Any], summary: dict[str, Any], values: pd.DataFrame | None = None
) -> dict[str, Any]:
    """``finding`` with ``result`` ("reproduced", "not reproduced" or "not checked") and ``detail``;
    ``values`` is the long metrics table, for a pooled finding."""
    metric = finding["metric"]
    means = _means(summary, metric)

    def out(ok: bool | None, detail: str) -> dict[str, Any]:
        result = "not checked" if ok is None else "reproduced" if ok else "not reproduced"
        return {**finding, "result": result, "detail": detail}

    if "rank" in finding:
        p = finding["pipeline"]
        if p not in means or len(means) < 2:
            return out(None, f"no {metric} for {p} and another pipeline")
        pick = max if finding["rank"] == "highest" else min
        best = pick(means, key=means.get)
        order = ", ".join(f"{k} {_fmt(v)}" for k, v in sorted(means.items(), key=lambda kv: -kv[1]))
        return out(best == p, f"{metric}: {order}")
    if "below" in finding or "above" in finding:
        p, q = finding["pipeline"], finding.get("below", finding.get("above"))
        if p not in means or q not in means:
            return out(None, f"no {metric} for {p} or {q}")
        ok = means[p] < means[q] if "below" in finding else means[p] > means[q]
        return out(ok, f"{metric}: {p} {_fmt(means[p])}, {q} {_fmt(means[q])}")
    if "above_metric" in finding and finding.get("pooled"):
        return out(*_pooled(finding, values))
    if "above_metric" in finding:
        other = _means(summary, finding["above_metric"])
        pipes = [p for p in finding["pipelines"] if p in means and p in other]
        if not pipes:
            return out(
                None, f"no {metric} and {finding['above_metric']} for {', '.join(finding['pipelines'])}"
            )
        parts = [f"{p}: {_fmt(means[p])} vs {_fmt(other[p])}" for p in pipes]
        return out(
            all(means[p] > other[p] for p in pipes),
            f"{metric} vs {finding['above_metric']}: " + "; ".join(parts),
        )
    if "significant" in finding:
        test = summary.get("metrics", {}).get(metric, {}).get("test") or {}
        stars = test.get("stars", "")
        if not stars:
            return out(None, f"no test of {metric}")
        return out((stars != "n.s.") == bool(finding["significant"]), f"{metric}: {test.get('report', '')}")
    raise ValueError(f"finding {finding.get('claim', finding)!r} has no rank, below/above or above_metric")


def check_all(
    findings: list[dict[str, Any]], summary: dict[str, Any], values: pd.DataFrame | None = None
) -> list[dict[str, Any]]:
    return [check(f, summary, values) for f in findings]


def _pooled(finding: dict[str, Any], values: pd.DataFrame | None) -> tuple[bool | None, str]:
    """M above N over every run of the pipelines pooled: Welch's t-test (scipy), two-sided at .05."""
    from scipy import stats as st

    m, n = finding["metric"], finding["above_metric"]
    if values is None or values.empty:
        return None, f"no runs to pool {m} and {n} over"
    rows = values[values["pipeline"].isin(finding["pipelines"])]
    a = rows.loc[rows["metric"] == m, "value"].dropna().to_numpy(float)
    b = rows.loc[rows["metric"] == n, "value"].dropna().to_numpy(float)
    if len(a) < 2 or len(b) < 2 or (np.ptp(a) == 0 and np.ptp(b) == 0):
        return None, f"too few runs (or no spread) to test {m} against {n}"
    res = st.ttest_ind(a, b, equal_var=False)
    t, p, df = float(res.statistic), float(res.pvalue), float(res.df)
    detail = (
        f"{m} {_fmt(a.mean())} vs {n} {_fmt(b.mean())} over {len(a)} and {len(b)} runs: "
        f"Welch t({df:.2f}) = {t:.2f}, p = {p:.3g}"
    )
    return bool(t > 0 and p < 0.05), detail


def markdown(checked: list[dict[str, Any]]) -> list[str]:
    """The report's section: one row per finding."""
    lines = [
        "",
        "## Published findings: reproduced here?",
        "",
        "| finding | here | our numbers | source |",
        "|---|---|---|---|",
    ]
    for f in checked:
        lines.append(f"| {f['claim']} | {f['result']} | {f['detail']} | {f.get('source', '')} |")
    return lines


def verdict(holds: int, of: int) -> str:
    """How robust a finding is across ``of`` checked settings, ``holds`` of which reproduce it."""
    if of == 0:
        return "not checked"
    if holds == of:
        return f"holds in all {of}" if of > 1 else "holds in 1 of 1"
    if holds == 0:
        return f"holds in none of {of}"
    if holds == 1:
        return f"fragile: holds in 1 of {of}"
    return f"holds in {holds} of {of}"


def with_sensitivity(checked: list[dict[str, Any]], grid: dict[str, Any]) -> list[dict[str, Any]]:
    """``checked`` with each finding's ``sensitivity``: ``holds`` (settings that reproduce it), ``of``
    (settings where it could be checked), ``verdict`` and ``fragile`` (holds in exactly one of
    several)."""
    out = []
    for i, f in enumerate(checked):
        results = [s["findings"][i]["result"] for s in grid["settings"] if i < len(s["findings"])]
        of = sum(r != "not checked" for r in results)
        holds = sum(r == "reproduced" for r in results)
        sens = {"holds": holds, "of": of, "verdict": verdict(holds, of), "fragile": holds == 1 and of > 1}
        out.append({**f, "sensitivity": sens})
    return out


_MARK = {"reproduced": "✓", "not reproduced": "✗", "not checked": "–"}


def sensitivity_markdown(
    checked: list[dict[str, Any]], grid: dict[str, Any] | None, note: str = ""
) -> list[str]:
    """The report's sensitivity section: one row per finding, one column per partner setting
    (✓ reproduced, ✗ not, – not checked), and the verdict; the settings listed below the table.
    Without a grid, the section is only ``note`` (why it was not run), or nothing."""
    if grid is None:
        return ["", "## Sensitivity to the simulated partner", "", note] if note else []
    settings = grid["settings"]
    design = f"{grid['participants']} participants x {grid['trials']} trials per setting"
    lines = [
        "",
        "## Sensitivity to the simulated partner",
        "",
        f"Every finding re-checked at {len(settings)} settings of the simulated partner ({design}; "
        "knobs are multipliers of the population's values, 1 the default). A finding that holds in "
        "only one setting is fragile.",
        "",
        "| finding | here | "
        + " | ".join(f"S{j}" for j in range(1, len(settings) + 1))
        + " | across settings |",
        "|---|---|" + "---|" * len(settings) + "---|",
    ]
    for i, f in enumerate(checked):
        marks = [_MARK[s["findings"][i]["result"]] if i < len(s["findings"]) else "–" for s in settings]
        sens = f.get("sensitivity", {})
        lines.append(
            f"| {f['claim']} | {f['result']} | " + " | ".join(marks) + f" | {sens.get('verdict', '')} |"
        )
    lines += ["", "Settings:", ""]
    lines += [f"- S{j}: {s['label']}" for j, s in enumerate(settings, 1)]
    return lines
