"""Subjective data: questionnaire answers summarised per scale and compared between conditions.

Answers are a CSV with columns ``participant, condition, item, score`` (one row per answer).
Scales name their items, the items to reverse-code, and the answer range; built in are
RoSAS (competence, warmth, discomfort; Carpinella et al. 2017, 9-point items) and raw
NASA-TLX (six 0–100 subscales; raw TLX is their mean, Hart 2006). Others come from a TOML
file::

    [scale.trust]
    items = ["t1", "t2", "t3"]
    reverse = ["t3"]
    min = 1
    max = 7

A scale's score for one participant in one condition is the mean of its (reverse-coded)
items. The report shows each scale's mean, SEM and 95 % CI per condition, Cronbach's alpha,
and the comparison between the conditions on the participants who answered in all of them:
with two conditions the paired test (``stats.compare_paired``); with three or more (the
co-manipulation study's four robot modes) Friedman's test (``stats.friedman``, pingouin's
``friedman``, tie-corrected chi²) with Tukey–Kramer comparisons of the mean within-participant
ranks (``stats.friedman_tukey_kramer``: MATLAB's ``multcompare`` on ``friedman``'s stats,
studentized range with infinite df from ``scipy.stats.studentized_range``), as the thesis
analysed its questionnaires.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .. import stats
from .summary import describe


@dataclass(frozen=True)
class Scale:
    name: str
    items: tuple[str, ...]
    reverse: tuple[str, ...] = ()
    low: float = 1
    high: float = 7


ROSAS = (
    Scale(
        "rosas_competence",
        ("reliable", "competent", "knowledgeable", "interactive", "responsive", "capable"),
        low=1,
        high=9,
    ),
    Scale(
        "rosas_warmth",
        ("organic", "sociable", "emotional", "compassionate", "happy", "feeling"),
        low=1,
        high=9,
    ),
    Scale(
        "rosas_discomfort", ("awkward", "scary", "strange", "awful", "dangerous", "aggressive"), low=1, high=9
    ),
)
NASA_TLX = (
    Scale(
        "nasa_tlx_raw",
        ("mental", "physical", "temporal", "performance", "effort", "frustration"),
        low=0,
        high=100,
    ),
)
BUILT_IN = {s.name: s for s in ROSAS + NASA_TLX}


def load_scales(path: str | Path) -> list[Scale]:
    """Scales from a TOML file (see the module docstring); errors name the file and the scale."""
    data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    out = []
    for name, d in data.get("scale", {}).items():
        items = tuple(d.get("items", ()))
        if not items:
            raise ValueError(f"{path}: scale {name!r} lists no items")
        bad = sorted(set(d.get("reverse", ())) - set(items))
        if bad:
            raise ValueError(f"{path}: scale {name!r} reverses {bad[0]!r}, which is not one of its items")
        out.append(
            Scale(name, items, tuple(d.get("reverse", ())), float(d.get("min", 1)), float(d.get("max", 7)))
        )
    return out


def load_answers(path: str | Path) -> pd.DataFrame:
    df = pd.read_csv(path)
    missing = sorted({"participant", "condition", "item", "score"} - set(df.columns))
    if missing:
        raise ValueError(
            f"{path}: the answers need the column {missing[0]!r} "
            "(columns: participant, condition, item, score)"
        )
    scores = pd.to_numeric(df["score"], errors="coerce")
    if scores.isna().any():
        row = int(scores.isna().to_numpy().nonzero()[0][0]) + 2  # the header is row 1
        raise ValueError(f"{path}: row {row}, column score: not a number: {df['score'].iloc[row - 2]!r}")
    return df.assign(score=scores, participant=df["participant"].astype(str), item=df["item"].astype(str))


def summarise_answers(answers: pd.DataFrame, scales: list[Scale]) -> dict[str, Any]:
    """Per scale: items found, Cronbach's alpha, per-condition cells and the paired test."""
    wide = answers.pivot_table(
        index=["participant", "condition"], columns="item", values="score", aggfunc="mean"
    )
    conditions = sorted(answers["condition"].astype(str).unique())
    out: dict[str, Any] = {"conditions": conditions, "scales": {}}
    for scale in scales:
        present = [i for i in scale.items if i in wide.columns]
        if not present:
            continue
        rev = [i for i in scale.reverse if i in present]
        coded = stats.reverse_code(wide[present], rev, scale.low, scale.high) if rev else wide[present]
        score = coded.mean(axis=1).rename("score").reset_index()
        alpha = stats.cronbach_alpha(coded.dropna()) if len(present) > 1 and len(coded.dropna()) > 2 else None
        cells = [describe(score[score["condition"] == c]["score"].to_numpy(), c).__dict__ for c in conditions]
        test = None
        if len(conditions) > 2:
            test = _friedman(score, conditions)
        elif len(conditions) == 2:
            paired = score.pivot(index="participant", columns="condition", values="score").dropna()
            a, b = paired[conditions[0]].to_numpy(), paired[conditions[1]].to_numpy()
            if len(paired) >= 3 and np.ptp(a - b) == 0:  # no spread: no test can say anything
                test = {"test": "none", "report": f"every difference is {a[0] - b[0]:g}", "stars": ""}
            elif len(paired) >= 3:
                res = stats.compare_paired(a, b)
                test = {"test": res.test, "report": res.result.report(), "stars": res.stars}
        out["scales"][scale.name] = {
            "items": present,
            "reversed": rev,
            "alpha": alpha,
            "cells": cells,
            "test": test,
            "range": [scale.low, scale.high],
        }
    return out


def _friedman(score: pd.DataFrame, conditions: list[str]) -> dict[str, Any] | None:
    """Friedman's test and Tukey–Kramer on ranks across three or more conditions (module text)."""
    wide = score.pivot(index="participant", columns="condition", values="score").dropna()
    if len(wide) < 3:
        return None
    if np.allclose(wide.to_numpy(), wide.to_numpy()[:, :1]):
        return {"test": "none", "report": "every participant scores all conditions alike", "stars": ""}
    long = wide.reset_index().melt(id_vars="participant", var_name="condition", value_name="score")
    res = stats.friedman(long, dv="score", within="condition", subject="participant")
    pairs = stats.friedman_tukey_kramer(long, dv="score", within="condition", subject="participant")
    post = "; ".join(f"{r.a}–{r.b} {stats.fmt_p(r.p)} {r.stars}".rstrip() for r in pairs)
    return {
        "test": "Friedman",
        "report": f"{res.report()}; Tukey–Kramer on ranks: {post}",
        "stars": res.stars,
        "n": len(wide),
        "posthoc": [
            {"a": r.a, "b": r.b, "mean_rank_a": r.mean_rank_a, "mean_rank_b": r.mean_rank_b,
             "diff": r.diff, "q": r.q, "p": r.p, "stars": r.stars}
            for r in pairs
        ],
    }  # fmt: skip


def markdown(summary: dict[str, Any]) -> list[str]:
    lines = [
        "",
        "## Questionnaires",
        "",
        "| scale | items | α | condition | n | mean | SEM | test |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, s in summary["scales"].items():
        alpha = "—" if s["alpha"] is None else f"{s['alpha']:.2f}"
        test = (s["test"] or {}).get("report", "—") + " " + (s["test"] or {}).get("stars", "")
        for c in s["cells"]:
            lines.append(
                f"| {name} | {len(s['items'])} ({len(s['reversed'])} reversed) | {alpha} | "
                f"{c['pipeline']} | {c['n']} | {c['mean']:.3g} | {c['sem']:.3g} | {test.strip()} |"
            )
    return lines
