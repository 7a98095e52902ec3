"""Numbers for a comparison report, from the long metrics table alone.

Per metric and pipeline: mean, SEM and a t-based 95 % CI over participants (each
participant's trials averaged first, so that every person counts once). Between
pipelines: the paired test the studies use (``stats.compare_paired`` for two pipelines,
repeated-measures ANOVA or Friedman for more), chosen by the normality of the paired
differences and reported with its effect size and stars.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats as st


@dataclass(frozen=True)
class Cell:
    pipeline: str
    n: int
    mean: float
    sem: float
    ci_low: float
    ci_high: float


def per_unit(df: pd.DataFrame, unit: str = "participant") -> tuple[pd.DataFrame, str]:
    """Values averaged per (unit, pipeline, metric): the unit is the participant when there
    are several, else the log (a single person's trials are then the paired units);
    ``unit="trial"`` (a study's ``[analysis] unit``) keeps every trial's row, paired by log."""
    if unit not in ("participant", "trial"):
        raise ValueError(f"unit must be 'participant' or 'trial', not {unit!r}")
    if unit == "trial" or df["participant"].nunique(dropna=True) <= 1:
        unit = "log_id"
    keyed = df.assign(unit=df[unit].astype(str))
    agg = keyed.groupby(["metric", "pipeline", "unit"], sort=True)["value"].mean().reset_index()
    return agg, unit


def describe(values: np.ndarray, pipeline: str) -> Cell:
    v = values[np.isfinite(values)]
    n = len(v)
    if n == 0:
        return Cell(pipeline, 0, float("nan"), float("nan"), float("nan"), float("nan"))
    mean = float(v.mean())
    sem = float(v.std(ddof=1) / np.sqrt(n)) if n > 1 else float("nan")
    half = float(st.t.ppf(0.975, n - 1) * sem) if n > 1 else float("nan")
    return Cell(pipeline, n, mean, sem, mean - half, mean + half)


#: The analyses that always take the repeated-measures ANOVA, and their sphericity rule.
RM_ANOVAS = {"rm-anova": "gg", "rm-anova-hf": "hf"}


def test_between(
    agg: pd.DataFrame, metric: str, pipelines: list[str], analysis: str = "auto"
) -> dict[str, Any] | None:
    """The paired comparison of ``metric`` between pipelines, on units present for all of them.

    With three or more pipelines, ``analysis="auto"`` picks repeated-measures ANOVA (with Tukey
    HSD) when the paired differences look normal and Friedman (with Nemenyi) otherwise;
    ``"rm-anova"`` always takes the ANOVA, as a study that reported it did (Greenhouse–Geisser
    where Mauchly's test rejects sphericity), ``"rm-anova-hf"`` likewise with Huynh–Feldt where
    Mauchly rejects (the co-manipulation thesis's rule; ``stats.rm_anova(sphericity="hf")``);
    ``"anova-oneway"`` takes the one-way ANOVA with the paired test beside it
    (``_oneway_and_paired``)."""
    from .. import stats

    wide = agg[agg["metric"] == metric].pivot(index="unit", columns="pipeline", values="value")
    wide = wide.reindex(columns=pipelines).dropna()
    if len(wide) < 3 or wide.shape[1] < 2:
        return None
    values = wide.to_numpy()
    if np.allclose(values, values[:, :1]):
        return {
            "test": "none",
            "why": "the pipelines give identical values",
            "report": "identical",
            "stars": "",
        }
    if np.allclose(np.ptp(np.diff(values, axis=1), axis=0), 0):
        # every unit differs by the same amount: no spread, so no test can say anything
        return {
            "test": "none",
            "why": "the paired differences do not vary",
            "report": "constant difference",
            "stars": "",
        }
    if analysis == "anova-oneway":
        return _oneway_and_paired(wide, pipelines)
    if wide.shape[1] == 2:
        res = stats.compare_paired(wide[pipelines[0]].to_numpy(), wide[pipelines[1]].to_numpy())
        why = (
            f"paired differences {'normal' if res.normality.normal else 'not normal'} "
            f"({res.normality.report()}): {res.test}"
        )
        return {
            "test": res.test,
            "why": why,
            "report": res.result.report(),
            "stars": res.stars,
            "detail": asdict(res),
        }
    long = wide.reset_index().melt(id_vars="unit", var_name="pipeline", value_name="value")
    diffs = np.diff(wide.to_numpy(), axis=1)
    normal = all(stats.shapiro(d).normal for d in diffs.T if np.ptp(d) > 0)
    if analysis in RM_ANOVAS or normal:
        sph = RM_ANOVAS.get(analysis, "gg")
        res = stats.rm_anova(long, dv="value", within="pipeline", subject="unit", sphericity=sph)
        posthoc = [
            asdict(r) | {"stars": r.stars} for r in stats.tukey_hsd(long, dv="value", between="pipeline")
        ]
        pairs = "; ".join(f"{r['a']}–{r['b']} {stats.fmt_p(r['p'])} {r['stars']}" for r in posthoc)
        correction = "Huynh–Feldt" if sph == "hf" else "Greenhouse–Geisser"
        why = (
            f"the study's analysis: repeated-measures ANOVA ({correction} when Mauchly's test rejects "
            "sphericity), Tukey HSD post hoc"
            if analysis in RM_ANOVAS
            else "differences between pipelines normal (Shapiro-Wilk): repeated-measures ANOVA, Tukey HSD"
        )
        post = f"Tukey HSD: {pairs}"
    else:
        res = stats.friedman(long, dv="value", within="pipeline", subject="unit")
        ph = stats.friedman_posthoc(long, dv="value", within="pipeline", subject="unit")
        posthoc = [asdict(r) | {"stars": r.stars} for r in ph.rows]
        post = "Nemenyi: " + "; ".join(
            f"{r['a']}–{r['b']} {stats.fmt_p(r['p'])} {r['stars']}" for r in posthoc
        )
        why = "differences between pipelines not normal (Shapiro-Wilk): Friedman test, Nemenyi post hoc"
    return {
        "test": type(res).__name__,
        "why": why,
        "report": f"{res.report()}; {post}",
        "stars": res.stars,
        "detail": asdict(res),
        "posthoc": posthoc,
    }


def _oneway_and_paired(wide: pd.DataFrame, pipelines: list[str]) -> dict[str, Any]:
    """``analysis="anova-oneway"``: the one-way ANOVA between pipelines over the per-unit values,
    as a study that reported F, df and p did (it ignores the pairing), with the paired test of
    two pipelines (``stats.compare_paired``) beside it as the alternative that respects it."""
    from .. import stats

    long = wide.reset_index().melt(id_vars="unit", var_name="pipeline", value_name="value")
    res = stats.anova_oneway(long, dv="value", between="pipeline")
    out = {
        "test": "Anova",
        "why": "the study's analysis: one-way ANOVA between the pipelines",
        "report": res.report(),
        "stars": res.stars,
        "detail": asdict(res),
    }
    if wide.shape[1] == 2:
        alt = stats.compare_paired(wide[pipelines[0]].to_numpy(), wide[pipelines[1]].to_numpy())
        out["report"] += f"; paired alternative: {alt.test}, {alt.result.report()} {alt.stars}".rstrip()
        out["paired"] = {"test": alt.test, "report": alt.result.report(), "stars": alt.stars}
    return out


def summarise(
    df: pd.DataFrame, metric_info: dict[str, dict], analysis: str = "auto", unit: str = "participant"
) -> dict[str, Any]:
    """Everything the report shows, as plain data (written to ``summary.json``); ``unit`` as
    :func:`per_unit`."""
    pipelines = sorted(df["pipeline"].unique())
    agg, unit = per_unit(df, unit)
    out: dict[str, Any] = {"unit": unit, "pipelines": pipelines, "metrics": {}}
    for metric in sorted(df["metric"].unique()):
        sub = agg[agg["metric"] == metric]
        cells = [asdict(describe(sub[sub["pipeline"] == p]["value"].to_numpy(), p)) for p in pipelines]
        if all(c["n"] == 0 for c in cells):
            continue  # not applicable to these runs (NaN everywhere)
        info = metric_info.get(metric, {})
        out["metrics"][metric] = {
            **info,
            "cells": cells,
            "test": test_between(agg, metric, pipelines, analysis),
        }
    return out
