"""The training report: the study's Table 4.3, CV scores, confusion matrices, importances, models.

``write_report(result, out)`` writes into ``out``:

- ``table43.md`` / ``table43.csv``: one row per model (its best configuration), columns WH,
  CD, CP (per-class accuracy) and total (the mean CV accuracy), as the study's Table 4.3;
- ``cv_scores.csv``: every configuration's accuracy under every CV scheme, and their mean;
- ``confusion_<model>.csv`` / ``.png``: out-of-fold counts, summed over the CV schemes (rows:
  true pattern, columns: predicted);
- ``importances.csv``, ``importance_groups.csv``, ``importances.png``: the random forest's
  impurity importances, per feature and summed by plane, force/torque and dyadic/individual;
- ``reduction.md`` / ``reduction.csv``: the 30 → 15 reduction (torque features dropped);
- ``models/<model>.skops`` (and ``models/rules.json``, ``models/rules-thesis.json``, the rule
  thresholds);
- ``summary.json``: everything above as data, with the design and provenance;
- ``report.md``: the tables and figures on one page.

Nothing in the files depends on the clock or the machine: the same result, the same bytes.
"""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .rules import PATTERNS

PNG_META = {"Software": None}  # no version string or date in the files


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update({"svg.hashsalt": "hrc-replay", "font.size": 9})
    return plt


def _png(fig) -> bytes:
    plt = _plt()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight", metadata=PNG_META)
    plt.close(fig)
    return buf.getvalue()


def confusion_figure(name: str, matrix: list[list[int]]) -> bytes:
    """Row-normalised shares as colour, counts and shares as text."""
    plt = _plt()
    m = np.asarray(matrix, dtype=float)
    share = m / np.maximum(m.sum(axis=1, keepdims=True), 1)
    fig, ax = plt.subplots(figsize=(3.0, 2.6))
    ax.imshow(share, cmap="Blues", vmin=0, vmax=1)
    for i in range(len(PATTERNS)):
        for j in range(len(PATTERNS)):
            colour = "white" if share[i, j] > 0.6 else "black"
            ax.text(
                j,
                i,
                f"{share[i, j]:.2f}\n({int(m[i, j])})",
                ha="center",
                va="center",
                color=colour,
                fontsize=8,
            )
    ax.set_xticks(range(len(PATTERNS)), PATTERNS)
    ax.set_yticks(range(len(PATTERNS)), PATTERNS)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    ax.set_title(name, fontsize=9)
    return _png(fig)


def importance_figure(imp: dict[str, Any]) -> bytes:
    plt = _plt()
    feats = sorted(imp["features"].items(), key=lambda kv: -kv[1])
    groups = imp["groups"]
    fig, (a, b) = plt.subplots(1, 2, figsize=(8.0, max(2.6, 0.17 * len(feats))), width_ratios=(2, 1))
    a.barh(range(len(feats)), [v for _, v in feats], color="#8da0cb", edgecolor="black", linewidth=0.4)
    a.set_yticks(range(len(feats)), [k for k, _ in feats], fontsize=7)
    a.invert_yaxis()
    a.set_xlabel("impurity importance")
    a.set_title("per feature", fontsize=9)
    keys = list(groups)
    b.barh(range(len(keys)), [groups[k] for k in keys], color="#fc8d62", edgecolor="black", linewidth=0.4)
    b.set_yticks(range(len(keys)), keys, fontsize=8)
    b.invert_yaxis()
    b.set_xlabel("summed importance")
    b.set_title("per group", fontsize=9)
    fig.tight_layout()
    return _png(fig)


def _md(df: pd.DataFrame) -> str:
    cols = list(df.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(str(v) for v in row) + " |" for row in df.itertuples(index=False)]
    return "\n".join(lines)


def _pct(v: float | None) -> str:
    return "—" if v is None or not np.isfinite(v) else f"{100 * v:.1f}"


def table43(summary: dict[str, Any]) -> pd.DataFrame:
    """Rows = models, columns WH, CD, CP, total (fractions)."""
    rows = []
    for fam in summary["models"]:
        info = summary["families"][fam]
        pc = info["per_class"]
        rows.append({"model": info["name"], **{p: pc[p] for p in PATTERNS}, "total": info["accuracy"]})
    return pd.DataFrame(rows, columns=["model", *PATTERNS, "total"])


def _notes(summary: dict[str, Any]) -> list[str]:
    t = summary["table"]
    notes = [
        f"Training table: {t['rows']} rows ({', '.join(f'{k} {v}' for k, v in t['class_rows'].items())}) "
        f"of {t['participants']} participants and {t['trials']} trials; features: {summary['features']} "
        f"({len(summary['feature_names'])}), version {summary['feature_version']}; seed {summary['seed']}.",
        "Scores: the mean accuracy over the cross-validation schemes "
        + ", ".join(summary["schemes"])
        + " (kfold-K: shuffled K-fold; subject-N: trained on N participants, tested on the others; "
        "trial-T: trained on T trial numbers, tested on the other trials; a subset scheme pools "
        "its seeded draws).",
        "Per-class accuracy: the share of the class's rows predicted right on held-out rows, "
        "averaged over the schemes.",
    ]
    fams = [summary["families"][f] for f in summary["models"]]
    sub = [
        f"{f['name']} cross-validated on {f['cv_rows']} and refitted on {f['refit_rows']} rows"
        for f in fams
        if f["cv_rows"] < t["rows"] or f["refit_rows"] < t["rows"]
    ]
    if sub:
        notes.append("Subsampled (seeded, rows drawn at random without replacement): " + "; ".join(sub) + ".")
    if summary["skipped_schemes"]:
        notes.append("Skipped (too few groups): " + "; ".join(summary["skipped_schemes"].values()) + ".")
    return notes


def write_report(result: dict[str, Any], out: str | Path) -> list[Path]:
    """Write the report folder (see the module text); returns the files written, sorted."""
    from ..atomic import atomic_path, write_atomic, write_text_atomic
    from .model_io import save_model

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    summary = result["summary"]
    written: list[Path] = []

    def put(name: str, data: str | bytes) -> None:
        p = out / name
        if isinstance(data, str):
            write_text_atomic(p, data)
        else:
            write_atomic(p, data)
        written.append(p)

    t43 = table43(summary)
    put("table43.csv", t43.to_csv(index=False, float_format="%.4f"))
    shown = t43.copy()
    for c in (*PATTERNS, "total"):
        shown[c] = [_pct(v) for v in t43[c]]
    shown.columns = ["Model", "WH (%)", "CD (%)", "CP (%)", "Total (%)"]
    t43_md = _md(shown)
    notes = _notes(summary)
    put(
        "table43.md",
        "# Table 4.3: classification accuracy per model\n\n" + t43_md + "\n\n" + "\n\n".join(notes) + "\n",
    )

    rows = []
    for fam in summary["models"]:
        for cfg in summary["families"][fam]["configs"]:
            rows.append(
                {
                    "model": fam,
                    "config": cfg["label"],
                    "mean": cfg["mean"],
                    **dict(zip(summary["schemes"], cfg["schemes"], strict=True)),
                }
            )
    put("cv_scores.csv", pd.DataFrame(rows).to_csv(index=False, float_format="%.4f"))

    md = ["# Training report", "", "## Table 4.3", "", t43_md, "", *[n + "\n" for n in notes]]
    md += ["## Best configurations", ""]
    for fam in summary["models"]:
        info = summary["families"][fam]
        n_cfg = len(info["configs"])
        acc = _pct(info["accuracy"])
        md.append(f"- **{info['name']}**: {info['best_label']} (best of {n_cfg}), CV accuracy {acc} %")
        if fam in ("rules", "rules-thesis"):
            th = ", ".join(f"{k} > {v:.3f}" for k, v in info["thresholds"].items())
            how = "derived on all rows" if fam == "rules" else "WH published, CD/CP derived on all rows"
            md[-1] += f"; thresholds ({how}): {th}"
    md += ["", "## Confusion matrices (out of fold, summed over the CV schemes)", ""]
    for fam in summary["models"]:
        info = summary["families"][fam]
        cm = pd.DataFrame(info["confusion"], index=list(PATTERNS), columns=list(PATTERNS))
        cm.index.name = "true \\ predicted"
        put(f"confusion_{fam}.csv", cm.to_csv())
        put(f"confusion_{fam}.png", confusion_figure(info["name"], info["confusion"]))
        md.append(f"![{info['name']}](confusion_{fam}.png)")
    md.append("")

    if "rf" in summary["families"]:
        imp = summary["families"]["rf"]["importances"]
        put(
            "importances.csv",
            pd.DataFrame(list(imp["features"].items()), columns=["feature", "importance"]).to_csv(
                index=False, float_format="%.6f"
            ),
        )
        put(
            "importance_groups.csv",
            pd.DataFrame(list(imp["groups"].items()), columns=["group", "importance"]).to_csv(
                index=False, float_format="%.6f"
            ),
        )
        put("importances.png", importance_figure(imp))
        grp = pd.DataFrame(
            [(k, f"{v:.3f}") for k, v in imp["groups"].items()], columns=["group", "importance"]
        )
        md += [
            "## Random forest: impurity importances",
            "",
            _md(grp),
            "",
            "![importances](importances.png)",
            "",
        ]

    red = summary.get("reduction")
    if red:
        rrows = [
            {
                "model": summary["families"][fam]["name"],
                "accuracy_30": r["accuracy_all"],
                "accuracy_15": r["accuracy"],
                "change": r["accuracy"] - r["accuracy_all"],
            }
            for fam, r in red["models"].items()
        ]
        rdf = pd.DataFrame(rrows)
        put("reduction.csv", rdf.to_csv(index=False, float_format="%.4f"))
        shown = pd.DataFrame(
            {
                "Model": rdf["model"],
                "30 features (%)": [_pct(v) for v in rdf["accuracy_30"]],
                "15 force features (%)": [_pct(v) for v in rdf["accuracy_15"]],
                "change (points)": [f"{100 * v:+.1f}" for v in rdf["change"]],
            }
        )
        text = (
            "The best configuration of each model, cross-validated again (same rows, same folds) on the "
            f"{len(red['features'])} force features; dropped: {', '.join(red['dropped'])}."
        )
        put("reduction.md", "# 30 → 15 features\n\n" + _md(shown) + "\n\n" + text + "\n")
        md += ["## 30 → 15 features (torque features dropped)", "", _md(shown), "", text, ""]

    meta_common = {k: summary[k] for k in ("version", "seed", "grid", "features", "feature_version")}
    meta_common["table_digest"] = summary["table"]["digest"]
    md += ["## Models", ""]
    for fam, est in result["estimators"].items():
        info = summary["families"][fam]
        meta = {
            **meta_common,
            "family": fam,
            "params": info["best_params"],
            "cv_accuracy": info["accuracy"],
            "per_class": info["per_class"],
            "refit_rows": info["refit_rows"],
        }
        path = save_model(out / "models" / f"{fam}.skops", est, result["feature_names"], meta)
        written.append(path)
        md.append(f"- `models/{fam}.skops`: {info['name']}, {info['best_label']}")
        if fam in ("rules", "rules-thesis"):
            with atomic_path(out / "models" / f"{fam}.json") as tmp:
                est.save_json(tmp)
            written.append(out / "models" / f"{fam}.json")
    md.append("")
    put("summary.json", json.dumps(summary, indent=2, sort_keys=True, allow_nan=False) + "\n")
    put("report.md", "\n".join(md))
    return sorted(written)


__all__ = ["confusion_figure", "importance_figure", "table43", "write_report"]
