"""Comparisons: ``compare``, ``report``, ``presets``."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from .common import EXIT_PLUGIN_BUG, Commands, MappingOpt, err

commands = Commands()

Executor = Annotated[str, typer.Option(help="serial or dask (a LocalCluster, or --scheduler).")]


@commands.command()
def compare(
    out: Annotated[Path, typer.Option(help="Directory for runs, metrics, design and the report.")],
    logs: Annotated[str | None, typer.Option(help="A directory of logs, a glob, or one log.")] = None,
    pipelines: Annotated[str | None, typer.Option(help="Comma-separated pipeline names, e.g. A,B.")] = None,
    scenario: Annotated[
        str | None, typer.Option(help="The scenario the logs come from (for the report).")
    ] = None,
    preset: Annotated[
        str | None, typer.Option(help="Run one of our studies' whole design (see `replay presets`).")
    ] = None,
    study: Annotated[
        str | None,
        typer.Option(help="Run the whole design of a study file (study.toml) or a registered study."),
    ] = None,
    participants: Annotated[
        int | None, typer.Option(help="With --preset/--study: fewer participants.")
    ] = None,
    trials: Annotated[int | None, typer.Option(help="With --preset/--study: fewer trials.")] = None,
    seeds: Annotated[int, typer.Option(help="Seeds per (log, pipeline): 0..N-1.")] = 1,
    closed_loop: Annotated[
        bool, typer.Option("--closed-loop", help="Re-simulate the world instead.")
    ] = False,
    from_s: Annotated[
        float | None,
        typer.Option(
            "--from",
            help="With --closed-loop: replay each log for S seconds with its recorded robot, then hand over "
            "to the world rebuilt from the log (see --partner).",
        ),
    ] = None,
    partner: Annotated[
        Path | None,
        typer.Option(
            help="With --closed-loop: the partner file (replay fit-partner) whose fitted people continue "
            "the logs (a hand-over at --from, default 0 s)."
        ),
    ] = None,
    recorded_pipeline: Annotated[
        str | None,
        typer.Option(
            help="With --closed-loop: the controller that drove the recorded robot; the report then gives "
            "the replay fidelity (each log re-simulated with it, against the recording)."
        ),
    ] = None,
    executor: Executor = "serial",
    workers: Annotated[int, typer.Option(help="Dask workers for a local cluster.")] = 2,
    scheduler: Annotated[str | None, typer.Option(help="Address of a running Dask scheduler.")] = None,
    questionnaire: Annotated[
        Path | None, typer.Option(help="CSV of answers: participant, condition, item, score.")
    ] = None,
    scales: Annotated[
        Path | None, typer.Option(help="TOML of custom scales (items, reverse, min, max).")
    ] = None,
    param: Annotated[
        list[str] | None,
        typer.Option(
            "--param",
            "-P",
            help="A pipeline's parameter as PIPELINE.NAME=VALUE (repeatable), PIPELINE as given to "
            "--pipelines, e.g. -P my_controller.py:make.gain=0.2.",
        ),
    ] = None,
    metric_names: Annotated[
        str | None,
        typer.Option(
            "--metrics",
            help="Comma-separated metric names, families or specs (my_metrics.py:fn); default every one.",
        ),
    ] = None,
    mapping: MappingOpt = None,
    rate: Annotated[
        float | None, typer.Option(help="Tick rate (Hz); default each log's scenario's control rate.")
    ] = None,
    retrain: Annotated[
        bool,
        typer.Option(
            "--retrain", help="With --preset/--study: train again, even where an identical training is kept."
        ),
    ] = False,
    sensitivity: Annotated[
        bool | None,
        typer.Option(
            "--sensitivity/--no-sensitivity",
            help="With --preset/--study: re-check the findings across the study's grid of partner "
            "settings ([sensitivity]); default: at the full design only, not when shrunk.",
            show_default=False,
        ),
    ] = None,
) -> None:
    """Every log against every pipeline with the same seeds; metrics, statistics and a report."""
    from ..report import find_logs, run_comparison
    from ..report.compare import attach_questionnaire
    from ..study_run import run_study

    if questionnaire is not None:  # checked and stored first, so that the report includes it
        attach_questionnaire(out, questionnaire, scales)

    if executor not in ("serial", "dask"):
        raise ValueError(f"--executor must be serial or dask, not {executor!r}")
    if preset and study:
        raise ValueError("compare takes --preset or --study, not both")
    if (preset or study) and (from_s is not None or partner or recorded_pipeline):
        raise ValueError("a study's hand-over is its file's [hand_over] table, not --from/--partner")
    if sensitivity is not None and not (preset or study):
        raise ValueError("--sensitivity/--no-sensitivity go with --preset or --study")
    if preset or study:
        md, page = run_study(
            preset or study,
            out,
            participants,
            trials,
            executor,
            workers,
            scheduler,
            retrain=retrain,
            sensitivity=sensitivity,
        )
    else:
        if not logs or not pipelines:
            raise ValueError("compare needs --logs and --pipelines (or --preset, or --study)")
        names = [p.strip() for p in pipelines.split(",") if p.strip()]
        scen_name = _scenario_label(scenario) if scenario else ""
        design = {"scenario": scen_name}
        md, page = run_comparison(
            find_logs(logs),
            names,
            out,
            seeds,
            closed_loop,
            executor,
            workers,
            scheduler,
            design,
            params=_scoped_params(param, names),
            metrics_chosen=metric_names,
            scenario=scenario if closed_loop and scenario else "",
            mapping=mapping,
            rate_hz=rate,
            from_s=from_s,
            partner=partner,
            recorded_pipeline=recorded_pipeline or "",
        )
    err.print(f"wrote {md} and {page}", markup=False)
    _job_errors(out)


def _job_errors(out: Path) -> None:
    """Say which jobs of a comparison failed (their results are written all the same); a job that
    failed in a plugin's own code is a bug: its frames are shown and the exit status is 1."""
    design = out / "design.json"
    errors = json.loads(design.read_text()).get("errors", []) if design.is_file() else []
    for e in errors[:5]:
        err.print(f"warning: job {Path(e['log']).name} x {e['pipeline']} failed: {e['error']}", markup=False)
    if len(errors) > 5:
        err.print(
            f"warning: ... and {len(errors) - 5} more failed jobs (design.json lists them)", markup=False
        )
    bugs = [e for e in errors if e.get("plugin_traceback")]
    if bugs:
        err.print(f"error: {bugs[0]['plugin_traceback'].rstrip()}", markup=False)
        err.print("(a bug in the plugin's code, not bad input; the results of the other jobs are written)")
        raise typer.Exit(EXIT_PLUGIN_BUG)


def _scenario_label(scenario: str) -> str:
    """A scenario's name (``--scenario`` may be a spec)."""
    from ..scenarios import get_scenario

    return get_scenario(scenario).name


def _scoped_params(items: list[str] | None, pipelines: list[str]) -> dict[str, dict[str, Any]]:
    """``-P PIPELINE.NAME=VALUE`` items as parameters per pipeline. PIPELINE is one given to
    --pipelines; NAME is the text after its last dot (a spec's path may hold dots too)."""
    from ..pipelines import parse_params

    out: dict[str, dict[str, Any]] = {}
    for item in items or []:
        lhs, eq, value = item.partition("=")
        pipe, dot, name = lhs.rpartition(".")
        if not eq or not dot or not pipe or not name:
            raise ValueError(
                f"-P {item!r}: compare takes PIPELINE.NAME=VALUE (the pipeline as given to --pipelines)"
            )
        if pipe not in pipelines:
            raise ValueError(f"-P {item!r}: {pipe!r} is not one of --pipelines ({', '.join(pipelines)})")
        out.setdefault(pipe, {}).update(parse_params([f"{name}={value}"]))
    return out


@commands.command()
def report(
    directory: Annotated[Path, typer.Argument(help="A directory written by `replay compare`.")],
) -> None:
    """Rebuild the report of a comparison from its stored results, without re-running anything."""
    from ..report import build_report

    md, page = build_report(directory)
    err.print(f"wrote {md} and {page}", markup=False)


@commands.command()
def presets(
    show: Annotated[
        str | None,
        typer.Option(help="Print this study's file (a name or a .toml path), to start yours from a copy."),
    ] = None,
) -> None:
    """The studies `replay compare --preset/--study` knows, with their designs."""
    from ..study import studies, study_text

    if show:
        sys.stdout.write(study_text(show))
        return
    for s in studies().values():
        print(s.describe())
