"""A preset's linear mixed model over several metrics at once (the pick-and-place study's idle time).

The per-pipeline tests of the report compare one metric between pipelines. The pick-and-place
study fitted instead one linear mixed model to both agents' idle times: ``value ~ agent *
condition`` with random slopes for condition and agent within participant (lme4:
``lmer(idle ~ agent * condition + (condition + agent | participant))``). A preset asks for it with
``design["mixed_model"] = {"title", "metrics": {level: metric}, "factor": "agent"}``; every
trial's value is one observation, the pipeline is the condition.

Tests of the fixed effects are Wald z, not the study's Satterthwaite t: statsmodels' ``MixedLM``
(the fit) gives no Satterthwaite degrees of freedom, pingouin has no mixed models, and
lmerTest (R, or pymer4) is not available here. With 10 participants a z test's p is somewhat
smaller than a t test's on few degrees of freedom; the section says so.
"""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

from ..atomic import write_text_atomic


def long_table(df: pd.DataFrame, spec: dict) -> pd.DataFrame:
    """One row per (participant, trial, condition, level) from the long metrics table."""
    factor = spec.get("factor", "agent")
    rows = []
    for level, name in spec["metrics"].items():
        sub = df[df["metric"] == name].dropna(subset=["value"])
        rows.append(
            pd.DataFrame(
                {
                    "participant": sub["participant"].astype(str),
                    "condition": sub["pipeline"].astype(str),
                    factor: level,
                    "value": sub["value"].astype(float),
                }
            )
        )
    return pd.concat(rows, ignore_index=True) if rows else pd.DataFrame()


def fit(df: pd.DataFrame, spec: dict):
    """The model ``value ~ factor * condition``, random ``~condition + factor`` per participant."""
    from .. import stats

    factor = spec.get("factor", "agent")
    data = long_table(df, spec)
    if data.empty or data["participant"].nunique() < 3 or data["value"].std() == 0:
        return None
    formula = f"value ~ C({factor}) * C(condition)"
    try:
        return stats.mixed_model(data, formula, "participant", re_formula=f"~C(condition) + C({factor})")
    except (ValueError, ArithmeticError, IndexError) as e:  # a singular design: say so, don't fail
        return str(e)


def mixed_model_section(d: Path, spec: dict) -> list[str]:
    """The report's section: one row per fixed effect (b, SE, t, p), the random-effect variances."""
    df = pd.read_parquet(Path(d) / "metrics.parquet")
    res = fit(df, spec)
    lines = ["", f"## {spec.get('title', 'Linear mixed model')}", ""]
    if res is None or isinstance(res, str):
        lines.append(f"Not fitted: {res or 'too few participants or no variation'}.")
        return lines
    write_text_atomic(
        Path(d) / "mixed_model.json",
        json.dumps([vars(f) | {"stars": f.stars} for f in res.fixed], indent=2, sort_keys=True, default=float)
        + "\n",
    )
    lines += [
        f"`{res.formula}`, random `{res.re_formula}` per participant (REML; "
        f"{res.n_obs} trials, {res.n_groups} participants; converged: {res.converged})",
        "",
        "Tests are Wald z (statsmodels' MixedLM): no library available here gives the study's "
        "Satterthwaite degrees of freedom (lmerTest), so p is from the normal distribution, somewhat "
        "smaller than a t test's with few participants.",
        "",
        "| term | b | SE | z | p | |",
        "|---|---|---|---|---|---|",
    ]
    from ..stats import fmt_p

    for f in res.fixed:
        lines.append(f"| {f.term} | {f.estimate:.3f} | {f.se:.3f} | {f.t:.2f} | {fmt_p(f.p)} | {f.stars} |")
    lines += ["", "Random effects: " + ", ".join(f"{n} {v:.4g}" for n, v in res.re_variances)]
    return lines
