"""``replay compare`` and ``replay report``: every log against every pipeline, then the report.

The design is paired: each log is replayed through every pipeline with the same seeds, so
pipelines are compared within the same trials. Results are stored first (runs, the long
metrics table, ``design.json``); the report is built from those files alone, so
``replay report DIR`` can rebuild it without re-running anything.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from ..metrics import evaluate, metrics, write_metrics
from ..run import Run, sha256_file


def evaluate_run(run: Run) -> list[dict]:
    """Every registered metric of one run, per trial (module level, so Dask can ship it)."""
    return evaluate(run)


def find_logs(spec: str | Path) -> list[Path]:
    """Logs named by a directory (every log inside), a glob, or one file."""
    p = Path(spec)
    if p.is_dir() and not (p / "metadata.yaml").is_file():
        found = sorted(
            q
            for q in p.iterdir()
            if q.suffix in (".mcap", ".bag", ".parquet", ".csv") or (q / "metadata.yaml").is_file()
        )
    elif p.exists():
        found = [p]
    else:
        found = sorted(Path().glob(str(spec))) if not p.is_absolute() else sorted(p.parent.glob(p.name))
    if not found:
        raise FileNotFoundError(f"{spec}: no logs found")
    return found


def run_comparison(
    logs: Sequence[Path],
    pipelines: Sequence[str],
    out: Path,
    seeds: int = 1,
    closed_loop: bool = False,
    executor: str = "serial",
    workers: int = 2,
    scheduler: str | None = None,
    design: dict[str, Any] | None = None,
    progress: bool = True,
    params: dict[str, dict[str, Any]] | None = None,
) -> tuple[Path, Path]:
    """Run the paired design, store metrics and design, build the report; returns its two files.

    Open loop replays every log through every pipeline; ``closed_loop`` re-simulates each log's
    participant and trial in its scenario's world instead. ``params[pipeline]`` are passed to
    that pipeline (a trained model, say)."""
    from ..pipelines import make_pipeline

    params = dict(params or {})
    for name in pipelines:  # fail before any work on a misspelt pipeline
        make_pipeline(name, **params.get(name, {}))
    out.mkdir(parents=True, exist_ok=True)
    seed_list = list(range(seeds))
    from ..batch import plan, run_sweep

    if closed_loop:
        jobs = plan(
            [str(p) for p in logs],
            list(pipelines),
            seed_list,
            _closed_rate(logs),
            mode="closed",
            params=params,
        )
    else:
        jobs = plan([str(p) for p in logs], list(pipelines), seed_list, params=params)
    sweep = run_sweep(
        jobs,
        out / "runs",
        executor=executor,
        workers=workers,
        scheduler=scheduler,
        progress=progress,
        evaluate=evaluate_run,
    )
    rows = [r for res in sweep.results for r in res.rows]
    errors = [
        {"log": res.job.log, "pipeline": res.job.pipeline, "seed": res.job.seed, "error": res.error}
        for res in sweep.results
        if res.status == "error"
    ]
    recordings = _recordings(out, [r for r in sweep.results if r.status != "error"])
    design = {**(design or {}), "recordings": recordings}
    write_metrics(rows, out)
    df = pd.read_parquet(out / "metrics.parquet") if rows else pd.DataFrame()
    from .. import __version__

    full = {
        "pipelines": list(pipelines),
        "seeds": seed_list,
        "mode": "closed" if closed_loop else "open",
        "n_logs": len(logs),
        "participants": sorted({str(x) for x in df.get("participant", pd.Series(dtype=str)).dropna()}),
        "trials": sorted({str(x) for x in df.get("trial", pd.Series(dtype=str)).dropna()}),
        "conditions": sorted({str(x) for x in df.get("condition", pd.Series(dtype=str)).dropna() if x}),
        "errors": errors,
        **(design or {}),
        "provenance": {
            "package": f"hrc-replay {__version__}",
            "inputs": {p.name: sha256_file(p) for p in logs},
            "command": " ".join(["replay", *sys.argv[1:]]) if Path(sys.argv[0]).name == "replay" else "",
            **((design or {}).get("provenance", {})),
        },
    }
    (out / "design.json").write_text(json.dumps(full, indent=2, sort_keys=True, default=str) + "\n")
    return build_report(out)


def _recordings(out: Path, results: list) -> list[str]:
    """rerun recordings of the first log's runs (seed 0, every pipeline), linked from the report."""
    from ..run import load_run
    from ..viz import run_to_rrd

    if not results:
        return []
    first = min(r.job.log for r in results)
    paths = []
    for res in results:
        if res.job.log == first and res.job.seed == 0:
            rrd = out / "rrd" / f"{Path(first).stem}-{res.job.pipeline}.rrd"
            rrd.parent.mkdir(parents=True, exist_ok=True)
            run_to_rrd(load_run(res.out_dir, first), rrd)
            paths.append(str(rrd.relative_to(out)))
    return sorted(paths)


def _closed_rate(logs: Sequence[Path]) -> float:
    """The closed-loop tick rate of the logs' scenario; every log must name one with a world."""
    from ..readers import open_log
    from ..scenarios import closed_loop_for

    rates = {closed_loop_for(dict(open_log(path).metadata), 0)[0].rate_hz for path in logs}
    if len(rates) != 1:
        raise ValueError(f"closed loop over logs of scenarios with different rates: {sorted(rates)} Hz")
    return rates.pop()


def build_report(out: str | Path) -> tuple[Path, Path]:
    """Rebuild ``report.md`` / ``report.html`` (and ``summary.json``) from stored results only."""
    from .render import bar_figure, distribution_figure, paired_figure, write_documents
    from .summary import per_unit, summarise

    d = Path(out)
    if not (d / "metrics.parquet").is_file():
        raise FileNotFoundError(f"{d}: no metrics.parquet (run `replay compare` first)")
    df = pd.read_parquet(d / "metrics.parquet")
    design = json.loads((d / "design.json").read_text()) if (d / "design.json").is_file() else {}
    info = {
        m.name: {"unit": m.unit, "family": m.family, "direction": m.direction, "definition": m.definition}
        for m in metrics().values()
    }
    analysis = str(design.get("analysis", "auto"))
    summary = summarise(df, info, analysis) if len(df) else {"unit": "log_id", "pipelines": [], "metrics": {}}
    (d / "summary.json").write_text(json.dumps(summary, indent=2, sort_keys=True, default=float) + "\n")
    figures: dict[str, bytes] = {}
    if len(df):
        agg, unit = per_unit(df)
        for name, m in summary["metrics"].items():
            values = df.loc[df["metric"] == name, "value"].dropna().to_numpy()
            if not values.size or (values == values[0]).all():
                # the same in every trial (a violation count of 0, say): the table says it all, and
                # three figures of one flat line would cost a report a tenth of its time for nothing
                continue
            figures[f"{name}-bar.png"] = bar_figure(name, m)
            figures[f"{name}-paired.png"] = paired_figure(name, agg, summary["pipelines"], unit)
            if not _one_value_per_unit(df, name, unit):
                # else the per-trial distribution holds exactly the paired figure's points
                figures[f"{name}-dist.png"] = distribution_figure(name, df, summary["pipelines"])
    refs = _references(design, summary)
    return write_documents(
        d, design, summary, figures, refs, _questionnaire(d), _sections(d, design, summary)
    )


def _one_value_per_unit(df: pd.DataFrame, metric: str, unit: str) -> bool:
    """Whether ``metric`` has at most one value per unit (participant or log) and pipeline: one
    trial each, one seed."""
    sub = df[df["metric"] == metric]
    return bool(sub.groupby([sub[unit].astype(str), "pipeline"]).size().max() <= 1)


def _sections(d: Path, design: dict, summary: dict) -> list[list[str]]:
    """A preset's extra sections: notes on the design, its training step, its findings checked."""
    from . import findings

    out = []
    if design.get("notes"):
        out.append(["", "## Notes on the design", "", *(f"- {n}" for n in design["notes"])])
    if design.get("mixed_model"):
        from .mixed import mixed_model_section

        out.append(mixed_model_section(d, design["mixed_model"]))
    training = d / "train" / "table43.md"
    if training.is_file():
        body = [ln for ln in training.read_text().splitlines() if not ln.startswith("# ")]
        out.append(["", "## Training: the interaction-pattern classifiers", "", *body])
    open_loop = d / "train" / "openloop.md"  # the co-transport preset's policies (issue #8)
    if open_loop.is_file():
        body = [ln for ln in open_loop.read_text().splitlines() if not ln.startswith("# ")]
        out.append(["", "## Open loop on the held-out demonstrations", "", *body])
    if design.get("findings"):
        checked = findings.check_all(design["findings"], summary)
        (d / "findings.json").write_text(json.dumps(checked, indent=2, sort_keys=True) + "\n")
        out.append(findings.markdown(checked))
    return out


def _questionnaire(d: Path) -> list[str] | None:
    """The questionnaire section, when answers were stored with the results."""
    from .questionnaire import BUILT_IN, load_answers, load_scales, markdown, summarise_answers

    if not (d / "questionnaire.csv").is_file():
        return None
    answers = load_answers(d / "questionnaire.csv")
    custom = load_scales(d / "scales.toml") if (d / "scales.toml").is_file() else []
    result = summarise_answers(answers, list(BUILT_IN.values()) + custom)
    (d / "questionnaire_summary.json").write_text(json.dumps(result, indent=2, sort_keys=True, default=float))
    return markdown(result)


def attach_questionnaire(out: Path, answers: Path, scales: Path | None = None) -> None:
    """Store questionnaire answers (and custom scales) with the results, checked first."""
    from .questionnaire import load_answers, load_scales

    load_answers(answers)
    if scales is not None:
        load_scales(scales)
    out.mkdir(parents=True, exist_ok=True)
    (out / "questionnaire.csv").write_bytes(Path(answers).read_bytes())
    if scales is not None:
        (out / "scales.toml").write_bytes(Path(scales).read_bytes())


def _references(design: dict, summary: dict) -> list[dict]:
    """The preset's published figures, each beside our mean for the same metric and pipeline."""
    out = []
    for ref in design.get("references", []):
        cells = summary["metrics"].get(ref["metric"], {}).get("cells", [])
        ours = next((c["mean"] for c in cells if c["pipeline"] == ref["pipeline"]), float("nan"))
        out.append({**ref, "ours": ours})
    return out
