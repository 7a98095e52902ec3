"""Results at a glance: every metric, each pipeline against the baseline, in one table.

One row per metric and pair (the baseline is the first pipeline named, or the one given). Each row
holds the two means over the paired units (participants, else logs), their difference (other −
baseline) with a t-based 95 % CI of the paired differences, the paired test chosen by the
normality of those differences (``stats.compare_paired``: paired t, else Wilcoxon) with why, its
statistic, p raw and Holm-adjusted across the metric's family (every pair of every metric of one
family is one family of tests), the effect size (Cohen's d_z, or Rosenthal's r), and whether the
other pipeline is better or worse by the metric's direction.

Metrics of the recorded human alone (open loop: the same for every pipeline) are left out here:
they are said once elsewhere (``recorded_only``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats as st

ALPHA = 0.05


def _same(values: pd.Series) -> bool:
    """Whether a group's values are all equal (all NaN counts as equal)."""
    v = values.to_numpy(dtype=float)
    nan = np.isnan(v)
    return bool(nan.all() or (not nan.any() and np.ptp(v) == 0))


def recorded_only(df: pd.DataFrame) -> list[str]:
    """Metrics whose values are the same for every pipeline in every trial (log, seed, segment,
    window): computed from recorded streams only, which no pipeline can change in open loop."""
    keys = [c for c in ("log_id", "seed", "segment", "window") if c in df.columns]
    n_pipes = df["pipeline"].nunique()
    out = []
    if n_pipes < 2 or not keys:
        return out
    for metric, sub in df.groupby("metric", sort=True):
        groups = sub.groupby(keys, dropna=False)["value"]
        if (groups.size() == n_pipes).all() and groups.agg(_same).all():
            out.append(str(metric))
    return out


def _paired(agg: pd.DataFrame, metric: str, a: str, b: str) -> tuple[np.ndarray, np.ndarray]:
    wide = agg[agg["metric"] == metric].pivot(index="unit", columns="pipeline", values="value")
    if a not in wide or b not in wide:
        return np.empty(0), np.empty(0)
    both = wide[[a, b]].dropna()
    return both[a].to_numpy(), both[b].to_numpy()


def _row(metric: str, info: dict, base: str, other: str, x: np.ndarray, y: np.ndarray) -> dict[str, Any]:
    """One contrast: ``y`` (other) against ``x`` (baseline), paired by unit."""
    from .. import stats

    d = y - x
    n = len(d)
    row: dict[str, Any] = {
        "metric": metric,
        "family": info.get("family", ""),
        "unit": info.get("unit", ""),
        "baseline": base,
        "pipeline": other,
        "n": n,
        "mean_baseline": float(x.mean()) if n else float("nan"),
        "mean": float(y.mean()) if n else float("nan"),
        "diff": float(d.mean()) if n else float("nan"),
        "ci_low": float("nan"),
        "ci_high": float("nan"),
        "test": "none",
        "why": "",
        "statistic": "",
        "p": float("nan"),
        "effect": "",
        "effect_size": float("nan"),
    }
    if n > 1:
        half = float(st.t.ppf(0.975, n - 1) * d.std(ddof=1) / np.sqrt(n))
        row["ci_low"], row["ci_high"] = row["diff"] - half, row["diff"] + half
    if n < 3:
        row["why"] = f"{n} paired units: too few for a test"
    elif np.allclose(d, 0):
        row["why"] = "identical values"
    elif np.allclose(d, d[0]):
        row["why"] = "the paired differences do not vary"
    else:
        res = stats.compare_paired(y, x)
        r = res.result
        row["test"] = res.test
        row["why"] = (
            f"differences {'normal' if res.normality.normal else 'not normal'} ({res.normality.report()})"
        )
        row["p"] = float(r.p)
        if res.test == "paired t":
            row["statistic"] = f"t({r.df}) = {r.t:.2f}"
            row["effect"], row["effect_size"] = "d_z", float(r.d)
        else:
            row["statistic"] = f"V = {r.V:g}"
            row["effect"], row["effect_size"] = "r", float(r.r)
    lower = str(info.get("direction", "")).startswith("lower")
    if np.isfinite(row["diff"]) and row["diff"] != 0 and info.get("direction"):
        row["better"] = bool((row["diff"] < 0) == lower)
    else:
        row["better"] = None
    return row


def _holm(rows: list[dict[str, Any]]) -> None:
    """``p_holm``: Holm's step-down adjustment across each family's tests (statsmodels)."""
    from statsmodels.stats.multitest import multipletests

    for row in rows:
        row["p_holm"] = float("nan")
    for family in sorted({r["family"] for r in rows}):
        tested = [r for r in rows if r["family"] == family and np.isfinite(r["p"])]
        if tested:
            adjusted = multipletests([r["p"] for r in tested], alpha=ALPHA, method="holm")[1]
            for r, p in zip(tested, adjusted, strict=True):
                r["p_holm"] = float(p)


def contrasts(
    df: pd.DataFrame,
    metric_info: dict[str, dict],
    pipelines: Sequence[str],
    baseline: str | None = None,
    skip: Sequence[str] = (),
    unit: str = "participant",
) -> list[dict[str, Any]]:
    """Every metric (but ``skip``) of the long table ``df``, each pipeline against ``baseline``
    (default the first of ``pipelines``), paired by ``unit`` (``summary.per_unit``): rows as plain
    data, for ``summary.json`` and the report."""
    from .summary import per_unit

    if df.empty or len(pipelines) < 2:
        return []
    base = baseline or pipelines[0]
    agg, _ = per_unit(df, unit)
    rows = []
    for metric in sorted(set(df["metric"]) - set(skip)):
        info = metric_info.get(metric, {})
        for other in (p for p in pipelines if p != base):
            x, y = _paired(agg, metric, base, other)
            if len(x):
                rows.append(_row(metric, info, base, other, x, y))
    _holm(rows)
    return rows


def arrow(row: dict[str, Any]) -> str:
    """▲ better, ▼ worse (by the metric's direction), = no difference, blank without a direction."""
    if row.get("better") is None:
        return "=" if row.get("diff") == 0 else ""
    return "▲ better" if row["better"] else "▼ worse"


def markdown(rows: list[dict[str, Any]]) -> list[str]:
    """The table at the top of the report."""
    if not rows:
        return []
    from .. import stats

    base = rows[0]["baseline"]
    out = [
        "## Results at a glance",
        "",
        f"Each pipeline against **{base}** (the baseline), per metric: means over the paired units, "
        "the difference with its 95 % CI, the paired test chosen by the normality of the differences, "
        "p adjusted by Holm across each metric family (raw p beside it), and the effect size. "
        "▲/▼: better/worse by the metric's direction.",
        "",
        "| metric | pipeline | baseline | mean | difference [95 % CI] | test | p (Holm) | p | effect | |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        unit = f" {r['unit']}" if r["unit"] and r["unit"] != "1" else ""
        ci = f" [{r['ci_low']:.3g}, {r['ci_high']:.3g}]" if np.isfinite(r["ci_low"]) else ""
        test = f"{r['test']}: {r['statistic']}" if r["test"] != "none" else r["why"]
        p_holm = stats.fmt_p(r["p_holm"]) if np.isfinite(r["p_holm"]) else "–"
        p = stats.fmt_p(r["p"]) if np.isfinite(r["p"]) else "–"
        effect = f"{r['effect']} = {r['effect_size']:.2f}" if r["effect"] else "–"
        out.append(
            f"| {r['metric']} | {r['pipeline']} | {r['mean_baseline']:.3g}{unit} | {r['mean']:.3g}{unit} "
            f"| {r['diff']:+.3g}{ci} | {test} | {p_holm} | {p} | {effect} | {arrow(r)} |"
        )
    return out
