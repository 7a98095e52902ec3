"""Figures and documents of a comparison report: ``report.md`` and a self-contained ``report.html``.

Figures follow the studies' style: bars of the mean with SEM error bars per pipeline,
per-participant paired lines, and per-trial distributions. Each is a PNG under
``figures/`` (linked from the Markdown) and embedded as base64 in the HTML, so the HTML is
one file that can be mailed. Matplotlib's PNG writer is given fixed metadata, so the same
results draw the same bytes.
"""

from __future__ import annotations

import base64
import html
import io
import re
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..atomic import write_atomic, write_text_atomic
from .contrasts import markdown as contrast_markdown

PNG_META = {"Software": None}  # no version string or date in the files


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update({"svg.hashsalt": "hrc-replay", "font.size": 9})
    return plt


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight", metadata=PNG_META)
    _plt().close(fig)
    return buf.getvalue()


def bar_figure(metric: str, info: dict[str, Any]) -> bytes:
    plt = _plt()
    cells = info["cells"]
    fig, ax = plt.subplots(figsize=(3.2, 2.6))
    x = np.arange(len(cells))
    ax.bar(
        x,
        [c["mean"] for c in cells],
        yerr=[c["sem"] for c in cells],
        capsize=4,
        color="#8da0cb",
        edgecolor="black",
        linewidth=0.6,
    )
    ax.set_xticks(x, [c["pipeline"] for c in cells], rotation=15)
    ax.set_ylabel(f"{metric} [{info.get('unit', '')}]")
    test = info.get("test")
    if test and test.get("stars") and len(cells) == 2:
        # a bracket over the two bars with the stars, as the studies draw it
        top = max(c["mean"] + (c["sem"] if np.isfinite(c["sem"]) else 0) for c in cells)
        span = max(abs(top), 1e-9)
        y = top + 0.08 * span
        ax.plot([0, 0, 1, 1], [y - 0.03 * span, y, y, y - 0.03 * span], color="black", linewidth=0.8)
        ax.text(0.5, y + 0.01 * span, test["stars"], ha="center", va="bottom")
        ax.set_ylim(top=y + 0.2 * span)
    ax.set_title(metric, fontsize=9)
    return _png(fig)


def paired_figure(metric: str, agg: pd.DataFrame, pipelines: list[str], unit: str) -> bytes:
    plt = _plt()
    wide = agg[agg["metric"] == metric].pivot(index="unit", columns="pipeline", values="value")
    wide = wide.reindex(columns=pipelines)
    fig, ax = plt.subplots(figsize=(3.2, 2.6))
    for _, row in wide.iterrows():
        ax.plot(range(len(pipelines)), row.to_numpy(), marker="o", color="grey", alpha=0.6, linewidth=0.8)
    ax.set_xticks(range(len(pipelines)), pipelines, rotation=15)
    ax.set_title(f"{metric}, per {unit}", fontsize=9)
    return _png(fig)


def distribution_figure(metric: str, df: pd.DataFrame, pipelines: list[str]) -> bytes:
    plt = _plt()
    sub = df[df["metric"] == metric]
    data = [sub[sub["pipeline"] == p]["value"].dropna().to_numpy() for p in pipelines]
    fig, ax = plt.subplots(figsize=(3.2, 2.6))
    ax.boxplot(data, showfliers=False)
    for i, d in enumerate(data, start=1):
        jitter = np.linspace(-0.12, 0.12, len(d)) if len(d) > 1 else np.zeros(len(d))
        ax.plot(i + jitter, d, ".", color="#fc8d62", alpha=0.7)
    ax.set_xticks(range(1, len(pipelines) + 1), pipelines, rotation=15)
    ax.set_title(f"{metric}, per trial", fontsize=9)
    return _png(fig)


def _fmt(v: float) -> str:
    return "—" if v is None or not np.isfinite(v) else f"{v:.4g}"


def metric_table(summary: dict[str, Any], family: str) -> list[list[str]]:
    rows = []
    for name, info in summary["metrics"].items():
        if info.get("family") != family:
            continue
        test = info.get("test") or {}
        for c in info["cells"]:
            rows.append(
                [
                    name,
                    info.get("unit", ""),
                    c["pipeline"],
                    str(c["n"]),
                    _fmt(c["mean"]),
                    _fmt(c["sem"]),
                    f"[{_fmt(c['ci_low'])}, {_fmt(c['ci_high'])}]",
                    test.get("report", "—"),
                    test.get("stars", ""),
                ]
            )
    return rows


def definitions(summary: dict[str, Any], family: str) -> list[str]:
    """One Markdown line per metric of ``family`` that has a definition: its unit, its direction and
    its definition (a plugin's metric too, from ``design.json`` when the plugin is gone)."""
    out = []
    for name, info in summary["metrics"].items():
        if info.get("family") == family and info.get("definition"):
            how = ", ".join(x for x in (info.get("unit", ""), info.get("direction", "")) if x)
            out.append(f"- **{name}** ({how}): {info['definition'].replace('``', '`')}")
    return out


HEAD = ["metric", "unit", "pipeline", "n", "mean", "SEM", "95 % CI", "test", ""]
#: the analyses a design may ask for instead of the automatic choice (``summary.test_between``)
ANALYSES = {
    "rm-anova": "a repeated-measures ANOVA whatever the normality test says (Greenhouse–Geisser when "
    "Mauchly's test rejects sphericity), then Tukey HSD",
    "rm-anova-hf": "a repeated-measures ANOVA whatever the normality test says (Huynh–Feldt when "
    "Mauchly's test rejects sphericity), then Tukey HSD",
    "anova-oneway": "a one-way ANOVA between the pipelines (F, df, p), with the paired test beside it",
}


def _md_table(rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(HEAD) + " |", "|" + "---|" * len(HEAD)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def _html_table(rows: list[list[str]]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in HEAD)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _inline(text: str) -> str:
    """Escaped text with Markdown's **bold** and `code` (RST's ``code`` too) as HTML."""
    out = html.escape(text.replace("``", "`"))
    out = re.sub(r"\*\*(.+?)\*\*", r"<b>\1</b>", out)
    return re.sub(r"`([^`]+)`", r"<code>\1</code>", out)


def _md_block_to_html(lines: list[str]) -> str:
    """A small Markdown block (``##`` headings, pipe tables, ``- `` items, paragraphs) as HTML."""
    out, table = [], []
    for ln in [*lines, ""]:
        if ln.startswith("|"):
            table.append(ln)
            continue
        if table:
            out.append(_md_to_html_table(table))
            table = []
        if ln.startswith("## "):
            out.append(f"<h2>{html.escape(ln[3:])}</h2>")
        elif ln.startswith("- "):
            out.append(f"<p>• {_inline(ln[2:])}</p>")
        elif ln.strip():
            out.append(f"<p>{_inline(ln)}</p>")
    return "\n".join(out)


def _md_to_html_table(lines: list[str]) -> str:
    """A Markdown pipe table (header, rule, rows) as an HTML table."""
    rows = [[c.strip() for c in ln.strip().strip("|").split("|")] for ln in lines if ln.startswith("|")]
    head, body = rows[0], rows[2:]
    return (
        "<table><thead><tr>"
        + "".join(f"<th>{html.escape(h)}</th>" for h in head)
        + "</tr></thead><tbody>"
        + "".join("<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in r) + "</tr>" for r in body)
        + "</tbody></table>"
    )


def recorded_section(summary: dict[str, Any], names: list[str]) -> list[str]:
    """The metrics with the same value for every pipeline in every trial: one table, no
    per-pipeline figures, the definitions, and why."""
    out = [
        "",
        "## Recorded, the same for every pipeline",
        "",
        "These metrics have the same value for every pipeline in every trial, so no figure or test could "
        "show a difference. In open loop every pipeline replays the same recording: a metric computed "
        "from recorded streams alone (the person's hand, the recorded robot), or from a part that every "
        "pipeline compared here shares (the same intent model, say), cannot differ. They describe the "
        "logs and are shown once.",
        "",
        "| metric | unit | n | mean | SEM | 95 % CI |",
        "|---|---|---|---|---|---|",
    ]
    for name in names:
        info = summary["metrics"].get(name)
        if info is None:
            continue
        c = info["cells"][0]
        out.append(
            f"| {name} | {info.get('unit', '')} | {c['n']} | {_fmt(c['mean'])} | {_fmt(c['sem'])} "
            f"| [{_fmt(c['ci_low'])}, {_fmt(c['ci_high'])}] |"
        )
    chosen = {"metrics": {n: summary["metrics"][n] for n in names if n in summary["metrics"]}}
    for fam in sorted({i.get("family", "") for i in chosen["metrics"].values()}):
        out += ["", *definitions(chosen, fam)]
    return out


def provenance_section(design: dict[str, Any]) -> list[str]:
    """Provenance as tables a reader can read: the input files (sha256, size), the package, each
    plugin's source hash and distribution, the command line and the seeds."""
    prov = dict(design.get("provenance", {}))
    out = ["", "## Provenance", ""]
    facts = [("package", prov.pop("package", "")), ("command", prov.pop("command", ""))]
    facts.append(("seeds", ", ".join(str(s) for s in design.get("seeds", []))))
    inputs = prov.pop("inputs", {})
    sizes = prov.pop("input_sizes", {})
    facts += [(k, str(v)) for k, v in sorted(prov.items())]
    out += ["| | |", "|---|---|", *(f"| {k} | {v or '–'} |" for k, v in facts)]
    if inputs:
        out += ["", "| input | sha256 | bytes |", "|---|---|---|"]
        out += [f"| {name} | {sha} | {sizes.get(name, '–')} |" for name, sha in sorted(inputs.items())]
    plugins = design.get("plugins", [])
    if plugins:
        out += ["", "| plugin | source sha256 | distribution |", "|---|---|---|"]
        for rec in plugins:
            dist = rec.get("distribution") or {}
            where = f"{dist.get('name', '')} {dist.get('version', '')}".strip() or "–"
            out.append(f"| {rec.get('spec', '')} | {rec.get('sha256', '–')} | {where} |")
    return out


def write_documents(
    out: Path,
    design: dict[str, Any],
    summary: dict[str, Any],
    figures: dict[str, bytes],
    references: list[dict] | None = None,
    questionnaire: list[str] | None = None,
    sections: list[list[str]] | None = None,
) -> tuple[Path, Path]:
    """``report.md`` (figures as files) and ``report.html`` (figures embedded).

    ``sections`` are extra Markdown blocks (a ``## title`` line, paragraphs, pipe tables) placed
    after the published figures: a preset's training step, its findings."""
    fig_dir = out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    for name, data in figures.items():
        write_atomic(fig_dir / name, data)
    recorded = set(summary.get("recorded_only", []))
    shown = {k: v for k, v in summary["metrics"].items() if k not in recorded}
    per_pipeline = {**summary, "metrics": shown}  # the detail sections: what the pipelines change
    families = sorted({i.get("family", "") for i in shown.values()})
    glance = contrast_markdown(summary.get("contrasts", []))
    md = ["# Comparison report", "", *glance, *([""] if glance else []), "## Design", ""]
    htm = [
        "<!doctype html><html><head><meta charset='utf-8'><title>hrc-replay report</title>",
        "<style>body{font-family:sans-serif;max-width:70em;margin:2em auto}table{border-collapse:collapse}"
        "td,th{border:1px solid #ccc;padding:2px 6px;font-size:90%}img{margin:4px}</style></head><body>",
        "<h1>Comparison report</h1>",
        *([_md_block_to_html(glance)] if glance else []),
        "<h2>Design</h2><ul>",
    ]
    for key in (
        "scenario",
        "pipelines",
        "seeds",
        "n_logs",
        "participants",
        "trials",
        "conditions",
        "mode",
        "shrunk",
    ):
        if key in design and design[key] not in ("", [], None):
            value = design[key]
            text = ", ".join(map(str, value)) if isinstance(value, list | tuple) else str(value)
            md.append(f"- **{key}**: {text}")
            htm.append(f"<li><b>{key}</b>: {html.escape(text)}</li>")
    md += ["", f"Units of analysis: each {summary['unit']}'s trials are averaged first.", ""]
    htm.append(f"</ul><p>Units of analysis: each {summary['unit']}'s trials are averaged first.</p>")
    md.append(
        "Tests: two pipelines are compared with a paired t-test when the paired differences pass "
        "Shapiro–Wilk (α = .05), else Wilcoxon's signed-rank test; more pipelines with a repeated-measures "
        "ANOVA (Greenhouse–Geisser when Mauchly's test rejects sphericity) or Friedman's test. "
        "Stars: * p < .05, ** p < .01, *** p < .001."
    )
    htm.append("<p>" + html.escape(md[-1]) + "</p>")
    analysis = design.get("analysis", "auto")
    if analysis in ANALYSES:
        md += ["", f"This design asks for the study's own analysis: {ANALYSES[analysis]}."]
        htm.append("<p>" + html.escape(md[-1]) + "</p>")
    for fam in families:
        rows = metric_table(per_pipeline, fam)
        defs = definitions(per_pipeline, fam)
        md += ["", f"## {fam or 'other'}", "", _md_table(rows), "", *defs, *([""] if defs else [])]
        htm += [f"<h2>{html.escape(fam or 'other')}</h2>", _html_table(rows)]
        if defs:  # the same lines, without the Markdown bold
            htm.append("<ul>" + "".join(f"<li>{_inline(d[2:])}</li>" for d in defs))
            htm.append("</ul>")
        htm.append("<div>")
        for name, info in shown.items():
            if info.get("family") != fam:
                continue
            if not any(f"{name}-{kind}.png" in figures for kind in ("bar", "paired", "dist")):
                md.append(f"({name}: the same value in every trial, or none; no figure)")
                htm.append(f"<p>{html.escape(md[-1])}</p>")
            for kind in ("bar", "paired", "dist"):
                fname = f"{name}-{kind}.png"
                if fname in figures:
                    md.append(f"![{name} {kind}](figures/{fname})")
                    b64 = base64.b64encode(figures[fname]).decode()
                    htm.append(f"<img alt='{name} {kind}' src='data:image/png;base64,{b64}'>")
            if f"{name}-paired.png" in figures and f"{name}-dist.png" not in figures:
                per = "participant" if summary["unit"] == "participant" else "log"
                md.append(f"({name}: one trial per {per} and pipeline; the paired figure shows every trial)")
                htm.append(f"<p>{html.escape(md[-1])}</p>")
        htm.append("</div>")
    if recorded:
        block = recorded_section(summary, sorted(recorded))
        md += block
        htm.append(_md_block_to_html(block))
    if references:
        md += [
            "",
            "## Published figures beside ours",
            "",
            "| metric | pipeline | published | ours | source |",
            "|---|---|---|---|---|",
        ]
        htm.append(
            "<h2>Published figures beside ours</h2><table><tr><th>metric</th><th>pipeline</th>"
            "<th>published</th><th>ours</th><th>source</th></tr>"
        )
        for r in references:
            cells = (r["metric"], r["pipeline"], r["published"], _fmt(r.get("ours")), r["source"])
            md.append("| " + " | ".join(str(c) for c in cells) + " |")
            htm.append(
                "<tr>"
                + "".join(
                    f"<td>{html.escape(str(x))}</td>"
                    for x in (r["metric"], r["pipeline"], r["published"], _fmt(r.get("ours")), r["source"])
                )
                + "</tr>"
            )
        htm.append("</table>")
    for block in sections or []:
        md += block
        htm.append(_md_block_to_html(block))
    if questionnaire:
        md += questionnaire
        htm += ["<h2>Questionnaires</h2>", _md_to_html_table(questionnaire)]
    block = provenance_section(design)
    md += block
    htm.append(_md_block_to_html(block))
    rrds = design.get("recordings", [])
    if rrds:
        md += ["", "## Recordings", ""] + [f"- [{Path(r).name}]({r})" for r in rrds]
        htm.append(
            "<h2>Recordings</h2><ul>"
            + "".join(f"<li><a href='{html.escape(r)}'>{html.escape(Path(r).name)}</a></li>" for r in rrds)
            + "</ul>"
        )
    htm.append("</body></html>")
    write_text_atomic(out / "report.md", "\n".join(md) + "\n")
    write_text_atomic(out / "report.html", "\n".join(htm) + "\n")
    return out / "report.md", out / "report.html"
