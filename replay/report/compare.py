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
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from ..atomic import write_atomic, write_text_atomic
from ..metrics import evaluate, metrics, write_metrics
from ..run import Run, sha256_file, size_bytes


@dataclass(frozen=True)
class Evaluator:
    """The chosen metrics of one run, per trial: a value Dask ships to its workers, which find each
    metric again by its name or spec (``()``: every registered metric)."""

    metrics: tuple[str, ...] = ()

    def __call__(self, run: Run) -> list[dict]:
        return evaluate(run, list(self.metrics) or None)

    def tag(self) -> str:
        """What tells this evaluation apart in a job's key: the repr where no metric is named by a
        spec; else the metrics as given (files by name) and each spec's source sha256, so that a
        metric whose source changed is computed again, and the key does not depend on the path."""
        from ..plugins import as_given, is_spec, provenance

        if not any(is_spec(m) for m in self.metrics):
            return repr(self)
        named = [provenance(m, as_given(m)) if is_spec(m) else m for m in self.metrics]
        return "Evaluator" + json.dumps(named, sort_keys=True)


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
    metrics_chosen: Sequence[str] | str | None = None,
    scenario: str = "",
    mapping: str | Path | None = None,
    plugins: Sequence[str] | None = None,
    rate_hz: float | None = None,
    report: bool = True,
    from_s: float | None = None,
    partner: str | Path | None = None,
    recorded_pipeline: str = "",
) -> tuple[Path, Path]:
    """Run the paired design, store metrics and design, build the report; returns its two files
    (``report=False``: only ``summary.json``, no recordings, documents or figures; returns
    ``summary.json`` and ``design.json``, as a study's sensitivity settings need).

    Open loop replays every log through every pipeline (names or specs) at its scenario's control
    rate (``rate_hz`` where given); ``closed_loop`` re-simulates each log's participant and trial
    in its scenario's world (``scenario``, a name or spec, where given) instead.
    ``params[pipeline]`` are passed to that pipeline (a trained model, say). ``metrics_chosen``
    names metrics, families or specs (default: every registered metric). ``plugins`` are the
    modules every worker imports first (default: those loaded in this process).

    A hand-over (closed loop with ``from_s`` or ``partner``) replays each log for ``from_s`` seconds
    and continues it with the person fitted in ``partner`` (``replay.handover``);
    ``recorded_pipeline`` names the controller that drove the recorded robot, and the report then
    shows each scenario's replay fidelity (``fidelity.json``, ``replay.fidelity``)."""
    from ..metrics import select_metrics
    from ..pipelines import make_pipeline
    from ..plugins import load_plugins

    plugins = list(load_plugins() if plugins is None else plugins)
    params = dict(params or {})
    names: dict[str, str] = {}
    for spec in pipelines:  # fail before any work on a misspelt pipeline
        name = make_pipeline(spec, **params.get(spec, {})).name
        if name in names.values():
            other = next(k for k, v in names.items() if v == name)
            raise ValueError(f"pipelines {spec!r} and {other!r} are both named {name!r}")
        names[spec] = name
    chosen = _metric_specs(metrics_chosen)
    hand_over = from_s is not None or bool(partner)
    if (hand_over or recorded_pipeline) and not closed_loop:
        raise ValueError("a hand-over (--from, --partner, --recorded-pipeline) goes with --closed-loop")
    if partner and not Path(partner).is_file():
        raise FileNotFoundError(f"{partner}: no such partner file (write one with `replay fit-partner`)")
    out.mkdir(parents=True, exist_ok=True)
    seed_list = list(range(seeds))
    from ..batch import plan, run_sweep

    mode = "closed" if closed_loop else "open"
    rates: float | dict[str, float]
    if closed_loop:
        rates = rate_hz or _closed_rate(logs, scenario)
    else:
        rates = {str(p): rate_hz or _open_rate(p, mapping) for p in logs}
    jobs = plan(
        [str(p) for p in logs],
        list(pipelines),
        seed_list,
        rates,
        mode=mode,
        params=params,
        plugins=plugins,
        mapping=mapping,
        scenario=scenario,
        from_s=(from_s or 0.0) if hand_over else None,
        partner=str(partner or ""),
    )
    sweep = run_sweep(
        jobs,
        out / "runs",
        executor=executor,
        workers=workers,
        scheduler=scheduler,
        progress=progress,
        evaluate=Evaluator(chosen),
    )
    rows = [r for res in sweep.results for r in res.rows]
    errors = [
        {
            "log": res.job.log,
            "pipeline": res.job.pipeline,
            "seed": res.job.seed,
            "error": res.error,
            **({"plugin_traceback": res.plugin_traceback} if res.plugin_traceback else {}),
        }
        for res in sweep.results
        if res.status == "error"
    ]
    recordings = _recordings(out, [r for r in sweep.results if r.status != "error"]) if report else []
    design = {**(design or {}), "recordings": recordings}
    if hand_over:
        design["hand_over"] = {
            "from_s": float(from_s or 0.0),
            "partner": Path(partner).name if partner else "",
            "partner_sha256": sha256_file(partner) if partner else "",
        }
    if recorded_pipeline:
        design["fidelity"] = _write_fidelity(out, logs, recorded_pipeline, partner, from_s or 0.0, progress)
    write_metrics(rows, out)
    df = pd.read_parquet(out / "metrics.parquet") if rows else pd.DataFrame()
    if not design.get("scenario") and "scenario" in df:  # the scenarios the logs name themselves
        design["scenario"] = ", ".join(sorted({str(x) for x in df["scenario"].dropna()} - {""}))
    from .. import __version__
    from ..metrics import get_metric
    from ..plugins import as_given, provenance

    used = [get_metric(n) for n in chosen] if chosen else list(select_metrics(None))
    full = {
        "pipelines": [names[p] for p in pipelines],
        "pipeline_specs": {names[p]: as_given(p) for p in pipelines},
        # what `replay report` imports again in a fresh process, and what each plugin's source was
        "plugins": [{**provenance(p, as_given(p)), "load": p} for p in plugins],
        # a plugin metric's unit, direction and definition, for a report rebuilt without the plugin
        "metric_info": {m.name: _info(m) for m in used if not m.builtin},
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
            "input_sizes": {p.name: size_bytes(p) for p in logs},
            "command": " ".join(["replay", *sys.argv[1:]]) if Path(sys.argv[0]).name == "replay" else "",
            **((design or {}).get("provenance", {})),
        },
    }
    write_text_atomic(out / "design.json", json.dumps(full, indent=2, sort_keys=True, default=str) + "\n")
    if not report:
        write_summary(out)
        return out / "summary.json", out / "design.json"
    return build_report(out)


def _write_fidelity(
    out: Path, logs: Sequence[Path], pipeline: str, partner: str | Path | None, from_s: float, progress: bool
) -> str:
    """Every log re-simulated with the controller that drove it and its fitted person:
    ``fidelity.json`` (each log's figures and the per-scenario medians); returns its name."""
    from rich.progress import track

    from ..fidelity import fidelity_summary, replay_fidelity

    rows = [
        replay_fidelity(p, pipeline, partner, from_s)
        for p in track(logs, description="replay fidelity", transient=True, disable=not progress)
    ]
    result = {"pipeline": pipeline, "from_s": from_s, "logs": rows, "summary": fidelity_summary(rows)}
    write_text_atomic(
        out / "fidelity.json", json.dumps(result, indent=1, sort_keys=True, default=float) + "\n"
    )
    return "fidelity.json"


def _info(m: Any) -> dict[str, str]:
    return {"unit": m.unit, "family": m.family, "direction": m.direction, "definition": m.definition}


def _metric_specs(choice: Sequence[str] | str | None) -> tuple[str, ...]:
    """The chosen metrics as names a worker finds again: registered names, and specs with their
    file paths made absolute; families expanded. () for every metric."""
    from ..metrics import select_metrics
    from ..plugins import is_spec, resolve

    items = [x.strip() for x in (choice.split(",") if isinstance(choice, str) else choice or ()) if x.strip()]
    out: list[str] = []
    for item in items:
        for m in select_metrics([item]):
            name = resolve(item) if is_spec(item) else m.name
            if name not in out:
                out.append(name)
    return tuple(out)


def _open_rate(path: Path, mapping: str | Path | None) -> float:
    """The open-loop tick rate of one log: its scenario's control rate (``prepare_log``)."""
    from ..prepare import prepare_log

    return prepare_log(path, mapping).rate_hz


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
            run = load_run(res.out_dir, first)
            rrd = out / "rrd" / f"{Path(first).stem}-{run.config.pipeline}.rrd"
            run_to_rrd(run, rrd)  # written atomically (log_to_rrd)
            paths.append(str(rrd.relative_to(out)))
    return sorted(paths)


def _closed_rate(logs: Sequence[Path], scenario: str = "") -> float:
    """The closed-loop tick rate of the logs' scenario (``scenario`` where given); every log must
    name one with a world."""
    from ..readers import open_log
    from ..scenarios import get_scenario, scenarios

    if scenario:
        return get_scenario(scenario).rate_hz
    known = scenarios()
    rates = set()
    for path in logs:
        name = str(open_log(path).metadata.get("scenario", ""))
        if name not in known or known[name].closed_loop is None:
            from ..scenarios import closed_loop_for

            closed_loop_for({"scenario": name}, 0)  # raises the message naming what is known
        rates.add(known[name].rate_hz)
    if len(rates) != 1:
        raise ValueError(f"closed loop over logs of scenarios with different rates: {sorted(rates)} Hz")
    return rates.pop()


def write_summary(out: str | Path) -> dict[str, Any]:
    """Compute ``summary.json`` (every metric's cells, tests and contrasts) from stored results only,
    write it, and return it."""
    return _write_summary(Path(out), *_stored(Path(out)))


def _stored(d: Path) -> tuple[pd.DataFrame, dict[str, Any]]:
    """A comparison's stored results: its long metrics table and its design."""
    if not (d / "metrics.parquet").is_file():
        raise FileNotFoundError(f"{d}: no metrics.parquet (run `replay compare` first)")
    return pd.read_parquet(d / "metrics.parquet"), _design_of(d)


def _write_summary(d: Path, df: pd.DataFrame, design: dict[str, Any]) -> dict[str, Any]:
    from .contrasts import contrasts, recorded_only
    from .summary import summarise

    _reload_plugins(design)
    info = {**design.get("metric_info", {}), **{m.name: _info(m) for m in metrics().values()}}
    analysis = str(design.get("analysis", "auto"))
    unit = str(design.get("unit", "participant"))
    summary = (
        summarise(df, info, analysis, unit) if len(df) else {"unit": "log_id", "pipelines": [], "metrics": {}}
    )
    # what no pipeline can change (open loop: metrics of the recorded human) is said once
    recorded = recorded_only(df) if len(df) and design.get("mode", "open") == "open" else []
    order = [p for p in design.get("pipelines", []) if p in summary["pipelines"]] or summary["pipelines"]
    summary["recorded_only"] = recorded
    summary["contrasts"] = contrasts(df, info, order, skip=recorded, unit=unit) if len(df) else []
    write_text_atomic(d / "summary.json", json.dumps(summary, indent=2, sort_keys=True, default=float) + "\n")
    return summary


def _design_of(d: Path) -> dict[str, Any]:
    return json.loads((d / "design.json").read_text()) if (d / "design.json").is_file() else {}


def build_report(out: str | Path) -> tuple[Path, Path]:
    """Rebuild ``report.md`` / ``report.html`` (and ``summary.json``) from stored results only."""
    from .render import bar_figure, distribution_figure, paired_figure, write_documents
    from .summary import per_unit

    d = Path(out)
    df, design = _stored(d)
    summary = _write_summary(d, df, design)
    unit = str(design.get("unit", "participant"))
    recorded = summary["recorded_only"]
    figures: dict[str, bytes] = {}
    if len(df):
        agg, unit = per_unit(df, unit)
        for name, m in summary["metrics"].items():
            values = df.loc[df["metric"] == name, "value"].dropna().to_numpy()
            if name in recorded or not values.size or (values == values[0]).all():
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
        d, design, summary, figures, refs, _questionnaire(d), _sections(d, design, summary, df)
    )


def _reload_plugins(design: dict) -> None:
    """Import the plugins a comparison used, as recorded in its ``design.json``; a plugin that is
    gone is said once (its metrics keep the unit, direction and definition stored with the design)."""
    from ..plugins import PluginError, load_plugins

    for rec in design.get("plugins", []):
        try:
            load_plugins([rec["load"]], env=False)
        except PluginError as exc:
            print(f"warning: plugin {rec.get('spec')} not loaded again: {exc}", file=sys.stderr)


def _one_value_per_unit(df: pd.DataFrame, metric: str, unit: str) -> bool:
    """Whether ``metric`` has at most one value per unit (participant or log) and pipeline: one
    trial each, one seed."""
    sub = df[df["metric"] == metric]
    return bool(sub.groupby([sub[unit].astype(str), "pipeline"]).size().max() <= 1)


def _sections(d: Path, design: dict, summary: dict, df: pd.DataFrame) -> list[list[str]]:
    """A study's extra sections: notes on the design, the mixed model, the sections its training step
    named (``design["sections"]``: a title and a Markdown file in the comparison's folder), its
    findings checked."""
    from . import findings

    out = []
    if design.get("notes"):
        out.append(["", "## Notes on the design", "", *(f"- {n}" for n in design["notes"])])
    if design.get("hand_over") or design.get("fidelity"):
        out.append(_hand_over_section(d, design))
    if design.get("mixed_model"):
        from .mixed import mixed_model_section

        out.append(mixed_model_section(d, design["mixed_model"]))
    for extra in design.get("sections", []):  # a study's own (a training step's tables)
        path = d / extra["file"]
        if path.is_file():
            body = [ln for ln in path.read_text().splitlines() if not ln.startswith("# ")]
            out.append(["", f"## {extra['title']}", "", *body])
    if design.get("findings"):
        checked = findings.check_all(design["findings"], summary, df)
        grid = _sensitivity(d, design)
        if grid is not None:
            checked = findings.with_sensitivity(checked, grid)
        write_text_atomic(d / "findings.json", json.dumps(checked, indent=2, sort_keys=True) + "\n")
        out.append(findings.markdown(checked))
        out.append(findings.sensitivity_markdown(checked, grid, design.get("sensitivity_note", "")))
    return out


def _hand_over_section(d: Path, design: dict) -> list[str]:
    """Where the closed loop took over the recordings, from whom, and how far to trust it: each
    scenario's replay fidelity (``fidelity.json``) beside the comparison."""
    h = design.get("hand_over", {})
    who = (
        f"the person fitted in `{h['partner']}`"
        if h.get("partner")
        else "the scenario's own simulated person"
    )
    lines = ["", "## Hand-over and replay fidelity", ""]
    if h:
        lines.append(
            f"Each recording was replayed for {h['from_s']:g} s with its recorded robot, then continued in "
            f"closed loop by each pipeline and {who}."
        )
    path = d / str(design.get("fidelity", ""))
    if not design.get("fidelity") or not path.is_file():
        return lines + [
            "",
            "No replay fidelity was measured (name the recorded robot's controller to get it).",
        ]
    fid = json.loads(path.read_text())
    lines += [
        "",
        f"Replay fidelity: each recording re-simulated from {fid['from_s']:g} s with the controller that "
        f"drove it (`{fid['pipeline']}`) and the same person, against the recording itself. The larger "
        "these errors, the less the closed-loop figures above can be trusted.",
        "",
        "| scenario | logs | figure | median over logs |",
        "|---|---|---|---|",
    ]
    for scen, s in fid["summary"].items():
        rows = [(f"{k} RMS error", v) for k, v in s["stream_rms"].items()]
        rows.append(("duration, absolute error (s)", s["duration_abs_err_s"]))
        rows += [(f"{k}, re-simulated - recorded (absolute)", v) for k, v in s["metric_abs_diff"].items()]
        for i, (k, v) in enumerate(rows):
            lines.append(f"| {scen if i == 0 else ''} | {s['logs'] if i == 0 else ''} | {k} | {v:.4g} |")
    return lines


def _sensitivity(d: Path, design: dict) -> dict[str, Any] | None:
    """The sensitivity grid's results this comparison's study ran (``design["sensitivity"]`` names
    the file), or None."""
    name = design.get("sensitivity")
    if not name or not (d / name).is_file():
        return None
    return json.loads((d / name).read_text())


def _questionnaire(d: Path) -> list[str] | None:
    """The questionnaire section, when answers were stored with the results."""
    from .questionnaire import BUILT_IN, load_answers, load_scales, markdown, summarise_answers

    if not (d / "questionnaire.csv").is_file():
        return None
    answers = load_answers(d / "questionnaire.csv")
    custom = load_scales(d / "scales.toml") if (d / "scales.toml").is_file() else []
    result = summarise_answers(answers, list(BUILT_IN.values()) + custom)
    text = json.dumps(result, indent=2, sort_keys=True, default=float)
    write_text_atomic(d / "questionnaire_summary.json", text)
    return markdown(result)


def attach_questionnaire(out: Path, answers: Path, scales: Path | None = None) -> None:
    """Store questionnaire answers (and custom scales) with the results, checked first."""
    from .questionnaire import load_answers, load_scales

    load_answers(answers)
    if scales is not None:
        load_scales(scales)
    out.mkdir(parents=True, exist_ok=True)
    write_atomic(out / "questionnaire.csv", Path(answers).read_bytes())
    if scales is not None:
        write_atomic(out / "scales.toml", Path(scales).read_bytes())


def _references(design: dict, summary: dict) -> list[dict]:
    """The preset's published figures, each beside our mean for the same metric and pipeline."""
    out = []
    for ref in design.get("references", []):
        cells = summary["metrics"].get(ref["metric"], {}).get("cells", [])
        ours = next((c["mean"] for c in cells if c["pipeline"] == ref["pipeline"]), float("nan"))
        out.append({**ref, "ours": ours})
    return out
