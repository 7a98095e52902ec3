"""The ``replay`` command: thin typer commands over the library.

Every command that reads a log turns a ``LogReadError`` into one line on stderr naming
the file, the place and the problem, and exits with status 2; nothing is half-written.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from functools import wraps
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from typer.core import TyperGroup

from . import __version__
from .plugins import PluginError, PluginFailure, blame, format_user_traceback, load_plugins
from .readers import LogReadError

GLOBAL_FLAGS = ("--debug",)
GLOBAL_OPTIONS = ("--plugin",)


class _Group(TyperGroup):
    """The app's group: ``--plugin X`` and ``--debug`` are accepted anywhere on the line (before
    or after the command), as the app's own options."""

    def parse_args(self, ctx: Any, args: list[str]) -> list[str]:
        front, rest, i = [], [], 0
        while i < len(args):
            a = args[i]
            if a == "--":
                rest += args[i:]
                break
            if a in GLOBAL_FLAGS:
                front.append(a)
            elif a in GLOBAL_OPTIONS and i + 1 < len(args):
                front += [a, args[i + 1]]
                i += 1
            elif a.split("=", 1)[0] in GLOBAL_OPTIONS and "=" in a:
                front.append(a)
            else:
                rest.append(a)
            i += 1
        return super().parse_args(ctx, front + rest)


app = typer.Typer(
    name="replay",
    cls=_Group,
    help="hrc-replay: offline log replay and evaluation for human-robot collaboration research.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
err = Console(stderr=True, highlight=False, soft_wrap=True)

EXIT_BAD_INPUT = 2
EXIT_PLUGIN_BUG = 1
_STATE = {"debug": False}


def _bug_in_plugin(exc: BaseException) -> None:
    """An exception raised in a user's plugin: what raised it, the plugin's own frames, exit 1."""
    if isinstance(exc, PluginFailure):
        err.print(f"error: {exc}", markup=False)
        cause = exc.__cause__ or exc
    else:
        who = blame(exc)
        plugin = who[0] if who else "?"
        err.print(
            f"error: plugin {plugin!r} raised {type(exc).__name__}: {' '.join(str(exc).split())}",
            markup=False,
        )
        cause = exc
    err.print(format_user_traceback(cause).rstrip(), markup=False)
    err.print("(a bug in the plugin's code, not bad input; --debug shows the whole traceback)", markup=False)
    raise typer.Exit(EXIT_PLUGIN_BUG)


def friendly(fn: Callable[..., Any]) -> Callable[..., Any]:
    """Bad input becomes one line and exit status 2, never a traceback; an exception raised in a
    plugin's code prints that code's frames and exits 1; ``--debug`` shows every traceback whole."""

    @wraps(fn)
    def run(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except typer.Exit:
            raise
        except Exception as exc:
            if _STATE["debug"]:
                raise
            if isinstance(exc, PluginFailure) or blame(exc) is not None:
                _bug_in_plugin(exc)
            if isinstance(exc, LogReadError | PluginError | ValueError | FileNotFoundError):
                err.print(f"error: {exc}", markup=False)
                raise typer.Exit(EXIT_BAD_INPUT) from None
            raise

    return run


def _version(value: bool) -> None:
    if value:
        print(f"hrc-replay {__version__}")
        raise typer.Exit()


@app.callback()
def main(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version and exit.")
    ] = False,
    plugin: Annotated[
        list[str] | None,
        typer.Option(
            "--plugin",
            help="A module (dotted name or file.py) to import first, whose pipelines, metrics, scenarios... "
            "register on import (repeatable; anywhere on the line; also HRC_REPLAY_PLUGINS, ':'-separated).",
        ),
    ] = None,
    debug: Annotated[bool, typer.Option("--debug", help="Show the whole traceback of any error.")] = False,
) -> None:
    """hrc-replay: offline log replay and evaluation for human-robot collaboration research."""
    _STATE["debug"] = debug
    friendly(load_plugins)(plugin or [])


PathArg = Annotated[
    Path, typer.Argument(help="A log: .mcap, ROS1 .bag, ROS2 bag directory, .csv or .parquet.")
]
MappingOpt = Annotated[
    Path | None,
    typer.Option("--mapping", "-m", help="A mapping TOML file (topic or columns -> canonical stream)."),
]


@app.command()
@friendly
def inspect(
    path: PathArg,
    json_out: Annotated[bool, typer.Option("--json", help="Print JSON only (for scripts).")] = False,
    salvage: Annotated[
        bool,
        typer.Option("--salvage", help="Read what is readable before any damage; list what was dropped."),
    ] = False,
    mapping: MappingOpt = None,
) -> None:
    """Show a log's format, time span, topics and the canonical streams they become."""
    from .readers import inspect_log

    info = inspect_log(path, mapping=mapping, salvage=salvage)
    if json_out:
        print(json.dumps(info, indent=2))
        return
    from rich.table import Table

    con = Console()
    con.print(f"[bold]{info['path']}[/bold]  format {info['format']}  {info['duration_s']:.3f} s")
    if info["topics"]:
        t = Table("topic", "type", "count", "stream")
        for row in info["topics"]:
            t.add_row(row["topic"], row["type"], str(row["count"]), row["stream"] or "-")
        con.print(t)
    s = Table("stream", "samples", "rate (Hz)", "columns")
    for row in info["streams"]:
        s.add_row(row["name"], str(row["count"]), f"{row['rate_hz']:.2f}", " ".join(row["columns"]))
    con.print(s)
    for w in info["warnings"]:
        con.print(f"[yellow]warning:[/yellow] {w}", markup=True, highlight=False)


@app.command()
@friendly
def convert(
    src: Annotated[Path, typer.Argument(help="The log to read (any format `replay inspect` reads).")],
    dst: Annotated[Path, typer.Argument(help="Where to write (file, or directory for a ROS2 bag).")],
    fmt: Annotated[
        str | None,
        typer.Option("--format", "-f", help="mcap, ros1, ros2 or parquet (default: from DST's suffix)."),
    ] = None,
    mapping: MappingOpt = None,
    salvage: Annotated[
        bool, typer.Option("--salvage", help="Convert what is readable before any damage.")
    ] = False,
    labels: Annotated[
        Path | None,
        typer.Option(help="A label store: write its labels of the log on /hrc_replay/labels (MCAP only)."),
    ] = None,
) -> None:
    """Convert a log to MCAP (ROS2 profile), a ROS1 bag, a ROS2 bag or Parquet."""
    from .readers import open_log
    from .readers.writers import FORMATS, format_from_suffix, write_log

    fmt = fmt or format_from_suffix(dst)
    if fmt not in FORMATS:
        raise ValueError(f"--format must be one of {', '.join(FORMATS)}, not {fmt!r}")
    if dst.resolve() == src.resolve():
        raise ValueError(f"{dst}: the output would overwrite the input")
    if labels is not None and fmt != "mcap":
        raise ValueError(f"--labels: only MCAP output has a label channel, not {fmt}")
    log = open_log(src, mapping=mapping, salvage=salvage)
    if labels is not None:
        from .labeling import LabelStore
        from .readers.label_channel import write_mcap_with_labels

        store, log_id = LabelStore(labels), _log_id(log, src)
        docs = [store.load(log_id, a) for a in store.annotators(log_id)]
        write_mcap_with_labels(log, dst, docs)
        n_seg = sum(len(d.segments) for d in docs)
        err.print(f"labels: {n_seg} segments of {log_id} by {len(docs)} annotators", markup=False)
    else:
        write_log(log, dst, fmt)
    for w in log.warnings:
        err.print(f"warning: {w}", markup=False)
    n = sum(len(s) for s in log.streams.values())
    err.print(f"wrote {dst} ({fmt}): {len(log.streams)} streams, {n} samples", markup=False)


@app.command()
@friendly
def bench(
    json_out: Annotated[bool, typer.Option("--json", help="Print the results as JSON.")] = False,
    duration_s: Annotated[
        float, typer.Option(help="Length of the generated log for the speed runs (s).")
    ] = 60.0,
    repeats: Annotated[int, typer.Option(help="Runs of each reader; the median is reported.")] = 5,
    memory_hours: Annotated[
        float, typer.Option(help="Length of the long log for the peak-memory run (h); 0 skips it.")
    ] = 1.0,
    out: Annotated[Path | None, typer.Option(help="Also write the JSON to this file.")] = None,
    sweep_jobs: Annotated[
        int, typer.Option(help="Jobs of the serial-against-Dask sweep benchmark; 0 skips it.")
    ] = 40,
    sweep_repeats: Annotated[int, typer.Option(help="Runs of each sweep; the median is reported.")] = 3,
    comanipulation: Annotated[
        bool, typer.Option(help="Run the co-manipulation section (open and closed loop against real time).")
    ] = True,
    assembly: Annotated[
        bool, typer.Option(help="Run the assembly section (the whole assembly preset against real time).")
    ] = True,
    pick_and_place: Annotated[
        bool, typer.Option(help="Run the pick-and-place section (the four DNF fields against real time).")
    ] = True,
    cotransport: Annotated[
        bool, typer.Option(help="Run the co-transport section (chunk inference latency, closed-loop speed).")
    ] = True,
) -> None:
    """Benchmarks: reader and engine speed, sweep speed-up on Dask, co-manipulation speed against real
    time, peak memory on a long log."""
    from .bench import run_benchmarks

    result = run_benchmarks(
        duration_s=duration_s,
        repeats=repeats,
        memory_hours=memory_hours,
        progress=not json_out,
        sweep_jobs=sweep_jobs,
        sweep_repeats=sweep_repeats,
        comanipulation=comanipulation,
        assembly=assembly,
        pick_and_place=pick_and_place,
        cotransport=cotransport,
    )
    text = json.dumps(result, indent=2, sort_keys=True)
    if out:
        out.write_text(text + "\n")
    if json_out:
        print(text)
    else:
        from .bench import summary_lines

        for line in summary_lines(result):
            print(line)


@app.command()
@friendly
def demo(
    out: Annotated[Path, typer.Option(help="Directory for everything the demo writes.")] = Path("demo-out"),
) -> None:
    """The main job on the bundled fixtures: replay the baseline pipelines, tables, report, .rrd files."""
    from .demo import run_demo

    for line in run_demo(out):
        print(line)


@app.command()
@friendly
def synth(
    scenario: Annotated[
        str, typer.Argument(help="Scenario name (see the list in --help of `replay synth`).")
    ],
    out: Annotated[Path, typer.Option(help="Directory for the logs (one per trial).")],
    participants: Annotated[int, typer.Option(help="Synthetic participants, numbered from 1.")] = 1,
    trials: Annotated[int, typer.Option(help="Trials per participant.")] = 1,
    seed: Annotated[int, typer.Option(help="Seed; the same seed gives the same bytes.")] = 0,
    fmt: Annotated[str, typer.Option("--format", help="mcap, ros1, ros2 or parquet.")] = "mcap",
    condition: Annotated[str, typer.Option(help="Condition name stored in each log's metadata.")] = "",
) -> None:
    """Synthesise logs of a scenario: assembly, comanipulation, cotransport, pick-and-place or
    reaching (each study's conditions are in the README)."""
    from rich.progress import track

    from .readers.writers import FORMATS, write_log
    from .scenarios import synthesize_logs

    if fmt not in FORMATS:
        raise ValueError(f"--format must be one of {', '.join(FORMATS)}, not {fmt!r}")
    suffix = {"mcap": ".mcap", "ros1": ".bag", "ros2": "", "parquet": ".parquet"}[fmt]
    logs = synthesize_logs(scenario, participants, trials, seed, condition)
    n = 0
    for log in track(
        logs, total=participants * trials, description="synthesising", console=err, transient=True
    ):
        write_log(log, out / f"{log.metadata['log_id']}{suffix}", fmt)
        n += 1
    err.print(f"wrote {n} {scenario} logs to {out}", markup=False)


@app.command("pipelines")
def list_pipelines(
    json_out: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """The registered pipelines, with the streams each reads and its parameters."""
    from .pipelines import pipelines

    rows = [
        {"name": e.name, "inputs": list(e.inputs), "params": e.params(), "summary": e.summary}
        for e in pipelines().values()
    ]
    if json_out:
        print(json.dumps(rows, indent=2))
        return
    from rich.table import Table

    t = Table("pipeline", "reads", "parameters", "what it does")
    for r in rows:
        t.add_row(
            r["name"],
            " ".join(r["inputs"]),
            " ".join(f"{k}={v}" for k, v in r["params"].items()),
            r["summary"],
        )
    Console().print(t)


PipelineOpt = Annotated[
    str,
    typer.Option(
        "--pipeline",
        "-p",
        help="A name from `replay pipelines`, or a factory as my_controller.py:make or package.module:make.",
    ),
]


@app.command()
@friendly
def run(
    log: PathArg,
    pipeline: PipelineOpt,
    out: Annotated[Path, typer.Option(help="Directory for outputs.parquet and manifest.json.")],
    seed: Annotated[int, typer.Option(help="Seed of the run's random generator.")] = 0,
    rate: Annotated[
        float | None,
        typer.Option(
            help="Tick rate of the virtual clock (Hz); default the control rate of the log's scenario "
            "(50 co-transport, 125 co-manipulation...), else 100."
        ),
    ] = None,
    mapping: MappingOpt = None,
    param: Annotated[
        list[str] | None,
        typer.Option(
            "--param", "-P", help="A pipeline parameter as NAME=VALUE (repeatable), e.g. model=rf.skops."
        ),
    ] = None,
) -> None:
    """Replay a log through a pipeline (open loop) and save the run with its manifest."""
    from .batch import Job, replay_job, save_job
    from .pipelines import find_pipeline

    find_pipeline(pipeline)  # a misspelt name or spec is reported as given, before it is made absolute
    job = Job(
        str(log),
        pipeline,
        seed,
        rate or 0.0,
        tuple(_pipeline_params(param).items()),
        plugins=load_plugins(),
        mapping=str(mapping or ""),
    )
    result = replay_job(job)
    manifest = save_job(result, job, out)
    err.print(f"wrote {out}: {len(result.outputs['intent/probs'])} ticks; manifest {manifest}", markup=False)


def _pipeline_params(items: list[str] | None) -> dict[str, Any]:
    from .pipelines import parse_params

    return parse_params(items or [])


@app.command()
@friendly
def view(
    path: Annotated[Path, typer.Argument(help="A log, or a run directory written by `replay run`.")],
    out: Annotated[Path, typer.Option(help="The .rrd file to write.")],
    log: Annotated[
        Path | None, typer.Option(help="For a run: the log it replayed (default: from its manifest).")
    ] = None,
    robot: Annotated[
        str | None, typer.Option(help="panda, ur5 or kinova: draw its end effector from joints.")
    ] = None,
    mapping: MappingOpt = None,
) -> None:
    """Write a rerun recording (.rrd) of a log or a run, with a default layout."""
    from .prepare import prepare_log
    from .run import load_run
    from .viz import log_to_rrd, run_to_rrd

    if path.is_dir() and (path / "manifest.json").is_file():
        result = load_run(path, log)
        run_to_rrd(result, out)
    else:
        log_to_rrd(prepare_log(path, mapping).log, out, robot=robot)
    err.print(f"wrote {out}", markup=False)


@app.command()
@friendly
def features(
    logs: Annotated[list[str], typer.Argument(help="Logs, directories of logs, or globs.")],
    out: Annotated[Path, typer.Option(help="The table to write: .parquet or .csv.")],
    per: Annotated[str, typer.Option(help="One row per tick, window or segment.")] = "window",
    window_s: Annotated[float, typer.Option(help="Window length for --per window (s).")] = 0.16,
    rate: Annotated[
        float | None,
        typer.Option(help="Control rate at which features are taken (Hz); default the log's scenario's."),
    ] = None,
    labels: Annotated[
        Path | None, typer.Option(help="A label store: take segments from it instead of the log's own.")
    ] = None,
    annotator: Annotated[str, typer.Option(help="Whose labels, with --labels.")] = "",
) -> None:
    """Build a labelled table of haptic features (per tick, window or label segment) from logs."""
    import pandas as pd

    from .atomic import atomic_path
    from .features import feature_table
    from .prepare import prepare_log
    from .report.compare import find_logs

    if out.suffix not in (".parquet", ".csv"):
        raise ValueError(f"{out}: the table must be .parquet or .csv")
    if labels is not None and not annotator:
        raise ValueError("--labels needs --annotator (whose labels to use)")
    paths = [p for spec in logs for p in find_logs(spec)]
    tables = []
    for path in paths:
        prepared = prepare_log(path, rate_hz=rate)
        log = prepared.log
        segments = None
        if labels is not None:
            from .labeling import LabelStore

            log_id = str(log.metadata.get("log_id") or path.stem)
            (doc,) = _saved_labels(LabelStore(labels), log_id, (annotator,))
            segments = doc.segments
        tables.append(feature_table(log, prepared.rate_hz, per, window_s, segments))
    table = pd.concat(tables, ignore_index=True)
    with atomic_path(out) as tmp:
        table.to_parquet(tmp, index=False) if out.suffix == ".parquet" else table.to_csv(tmp, index=False)
    counts = ", ".join(f"{k or '(none)'} {v}" for k, v in sorted(table.label.value_counts().items()))
    err.print(f"wrote {out}: {len(table)} rows from {len(paths)} logs; labels: {counts}", markup=False)


@app.command()
@friendly
def train(
    source: Annotated[
        list[str], typer.Argument(help="Logs, directories or globs of logs, or one feature table (.parquet).")
    ],
    out: Annotated[Path, typer.Option(help="Directory for the training report and the model files.")],
    models: Annotated[str, typer.Option(help="Comma-separated: rf, svm, mlp, rules.")] = "rf,svm,mlp,rules",
    feature_set: Annotated[
        str, typer.Option("--features", help="all (30) or force (the 15 force features).")
    ] = "all",
    grid: Annotated[
        str, typer.Option(help="full (the study's grids, ten CVs) or quick (one each, 3 CVs).")
    ] = "full",
    labels: Annotated[
        Path | None, typer.Option(help="A label store: take segments from it instead of the logs' own.")
    ] = None,
    annotator: Annotated[str, typer.Option(help="Whose labels, with --labels.")] = "",
    per: Annotated[
        str, typer.Option(help="Rows of the feature table built from logs: window or tick.")
    ] = "window",
    window_s: Annotated[float, typer.Option(help="Window length for --per window (s).")] = 0.16,
    seed: Annotated[int, typer.Option(help="Seed of the K-fold shuffles, subsamples and models.")] = 0,
    jobs: Annotated[int, typer.Option(help="Parallel fits (the results do not depend on it).")] = 2,
) -> None:
    """Train the pattern classifiers (grid search, ten cross-validations) and write their report."""
    import time

    from .learn.train import read_table, table_from_logs, train_models
    from .report.compare import find_logs

    t0 = time.perf_counter()
    table = read_table(source[0]) if len(source) == 1 else None
    if table is None:
        if per not in ("window", "tick"):
            raise ValueError(f"--per must be window or tick, not {per!r}")
        paths = [p for spec in source for p in find_logs(spec)]
        table = table_from_logs(paths, per, window_s, labels=labels, annotator=annotator, n_jobs=jobs)
        err.print(f"feature table: {len(table)} rows from {len(paths)} logs", markup=False)
    result = train_models(
        table, _names(models), feature_set, grid, n_jobs=jobs, seed=seed, out=out, progress=err.print
    )
    s = result["summary"]
    for fam in s["models"]:
        f = s["families"][fam]
        pc = " ".join(f"{k} {100 * v:.1f}" for k, v in f["per_class"].items() if v is not None)
        print(f"{f['name']}: {100 * f['accuracy']:.1f} % ({pc}); best {f['best_label']}")
    print(f"wrote {out}/table43.md, {len(result['files'])} files, in {time.perf_counter() - t0:.0f} s")


@app.command("train-policy")
@friendly
def train_policy_cmd(
    model: Annotated[str, typer.Option(help="act, act_force (or act-force) or afc.")],
    logs: Annotated[str, typer.Option(help="A directory of logs, a glob, or one log (co-transport demos).")],
    out: Annotated[
        Path, typer.Option(help="The model file to write (checkpoints go to checkpoints/<stem>/ beside it).")
    ],
    steps: Annotated[int, typer.Option(help="Optimiser steps.")] = 2000,
    seed: Annotated[
        int, typer.Option(help="Seed of the weights, batches and noise; the same seed, the same file.")
    ] = 0,
    resume: Annotated[
        bool, typer.Option("--resume", help="Continue from the latest matching checkpoint.")
    ] = False,
    split: Annotated[
        str, typer.Option(help="Logs to train on: train (metadata split; none counts as train) or all.")
    ] = "train",
    checkpoint_every: Annotated[int, typer.Option(help="Steps between checkpoints (0: none).")] = 500,
    width: Annotated[int | None, typer.Option(help="Model width (default: the CPU configuration's).")] = None,
    heads: Annotated[int | None, typer.Option(help="Attention heads.")] = None,
    ff: Annotated[int | None, typer.Option(help="Feed-forward width.")] = None,
    enc_layers: Annotated[int | None, typer.Option(help="Transformer encoder layers.")] = None,
    dec_layers: Annotated[int | None, typer.Option(help="Transformer decoder layers.")] = None,
    chunk: Annotated[int | None, typer.Option(help="Frames per predicted chunk (50 Hz).")] = None,
    execute: Annotated[int | None, typer.Option(help="Frames executed per chunk before re-planning.")] = None,
    batch: Annotated[int | None, typer.Option(help="Batch size.")] = None,
    lr: Annotated[float | None, typer.Option(help="Learning rate (AdamW).")] = None,
    noise: Annotated[
        float | None, typer.Option(help="Input noise, fraction of the normalised range (< 0.03).")
    ] = None,
    progress: Annotated[
        bool, typer.Option("--progress/--no-progress", help="Show the progress bar with the loss.")
    ] = True,
) -> None:
    """Train an action-chunking policy (ACT, ACT_force, AFC) on co-transport logs and write its model file."""
    from .learn.act import PolicyConfig
    from .learn.act.train import train_policy

    if split not in ("train", "all"):
        raise ValueError(f"--split must be train or all, not {split!r}")
    given = {"width": width, "heads": heads, "ff": ff, "enc_layers": enc_layers, "dec_layers": dec_layers}
    given.update(chunk=chunk, execute=execute, batch=batch, lr=lr, noise=noise)
    cfg = PolicyConfig(model.strip(), **{k: v for k, v in given.items() if v is not None})
    r = train_policy(
        logs,
        cfg,
        out,
        steps,
        seed,
        resume=resume,
        progress=progress,
        checkpoint_every=checkpoint_every,
        split=None if split == "all" else split,
    )
    if resume and r["resumed_from"] is None:
        err.print("note: no matching checkpoint to resume from; trained from step 0", markup=False)
    again = f" (resumed at step {r['resumed_from']})" if r["resumed_from"] is not None else ""
    print(
        f"wrote {out}: {cfg.model}, {r['steps']} steps{again} on {r['logs']} logs ({r['frames']} frames), "
        f"loss {r['first_loss']:.4f} -> {r['last_loss']:.4f}, in {r['seconds']:.0f} s"
    )


Executor = Annotated[str, typer.Option(help="serial or dask (a LocalCluster, or --scheduler).")]


@app.command()
@friendly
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
) -> None:
    """Every log against every pipeline with the same seeds; metrics, statistics and a report."""
    from .report import find_logs, run_comparison
    from .report.compare import attach_questionnaire
    from .study_run import run_study

    if questionnaire is not None:  # checked and stored first, so that the report includes it
        attach_questionnaire(out, questionnaire, scales)

    if executor not in ("serial", "dask"):
        raise ValueError(f"--executor must be serial or dask, not {executor!r}")
    if preset and study:
        raise ValueError("compare takes --preset or --study, not both")
    if preset or study:
        md, page = run_study(preset or study, out, participants, trials, executor, workers, scheduler)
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
    from .scenarios import get_scenario

    return get_scenario(scenario).name


def _scoped_params(items: list[str] | None, pipelines: list[str]) -> dict[str, dict[str, Any]]:
    """``-P PIPELINE.NAME=VALUE`` items as parameters per pipeline. PIPELINE is one given to
    --pipelines; NAME is the text after its last dot (a spec's path may hold dots too)."""
    from .pipelines import parse_params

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


@app.command()
@friendly
def report(
    directory: Annotated[Path, typer.Argument(help="A directory written by `replay compare`.")],
) -> None:
    """Rebuild the report of a comparison from its stored results, without re-running anything."""
    from .report import build_report

    md, page = build_report(directory)
    err.print(f"wrote {md} and {page}", markup=False)


@app.command()
@friendly
def presets(
    show: Annotated[
        str | None,
        typer.Option(help="Print this study's file (a name or a .toml path), to start yours from a copy."),
    ] = None,
) -> None:
    """The studies `replay compare --preset/--study` knows, with their designs."""
    from .study import studies, study_text

    if show:
        sys.stdout.write(study_text(show))
        return
    for s in studies().values():
        print(s.describe())


new_app = typer.Typer(
    help="Write the skeleton of a plugin of one's own, with a test beside it.", no_args_is_help=True
)
app.add_typer(new_app, name="new")


@new_app.command("pipeline")
@friendly
def new_pipeline(
    name: Annotated[str, typer.Argument(help="The file's name without .py (letters, digits, _).")],
    out: Annotated[Path, typer.Option(help="The folder to write NAME.py and test_NAME.py into.")] = Path("."),
) -> None:
    """Write NAME.py (an intent model, a controller and the factory `make`) and test_NAME.py beside it."""
    from .scaffold import write_pipeline

    module, test = write_pipeline(name, out)
    err.print(f"wrote {module} and {test}", markup=False)
    err.print(
        f"next: python -m pytest {test}; replay run LOG -p {module}:make --out out/{name}", markup=False
    )


LabelsDir = Annotated[Path, typer.Option(help="The label store's directory.")]
LogId = Annotated[str, typer.Option(help="The log id whose labels are meant.")]
SampleRate = Annotated[float, typer.Option(help="Samples per second at which labels are compared.")]

label_app = typer.Typer(
    help="Label segments of logs: suggestions, agreement, merging, import and export (CSV, Label Studio),"
    " rerun views.",
    no_args_is_help=True,
)
LabelFormat = Annotated[str, typer.Option("--format", help="csv or label-studio (Label Studio's JSON).")]
AnnotatorOpt = Annotated[str, typer.Option(help="Whose labels (the annotator's name in the store).")]
app.add_typer(label_app, name="label")


def _saved_labels(store, log: str, annotators: tuple[str, ...]) -> list:
    """Each annotator's current labels of ``log``; an error names one who has none."""
    docs = [store.load(log, name) for name in annotators]
    for d in docs:
        if d.version == 0:
            raise ValueError(f"{store.root}: no labels of {log} by {d.annotator}")
    return docs


def _log_id(log, path: Path) -> str:
    """The id a log's labels are stored under: its ``log_id``, else the file's name without suffix."""
    return str(log.metadata.get("log_id") or path.stem)


def _names(text: str | None) -> list[str]:
    return [x.strip() for x in (text or "").split(",") if x.strip()]


@label_app.command("agree")
@friendly
def label_agree(
    a: Annotated[str, typer.Argument(help="The first annotator's name.")],
    b: Annotated[str, typer.Argument(help="The second annotator's name.")],
    labels: LabelsDir,
    log: LogId,
    rate: SampleRate = 100.0,
    json_out: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """Cohen's kappa, per-class agreement, the confusion matrix and boundary offsets of two annotators."""
    from dataclasses import asdict

    from .labeling import LabelStore
    from .labeling.agreement import agreement

    store = LabelStore(labels)
    docs = _saved_labels(store, log, (a, b))
    res = agreement(docs[0].segments, docs[1].segments, rate_hz=rate)
    if json_out:
        print(json.dumps(asdict(res), indent=2))
        return
    print(res.report())
    width = max(len(x) for x in res.labels) + 2
    print(f"{a} \\ {b}".ljust(width) + "".join(x.rjust(width) for x in res.labels))
    for lab, row in zip(res.labels, res.confusion, strict=True):
        print(lab.ljust(width) + "".join(str(n).rjust(width) for n in row))
    for lab, c in res.per_class.items():
        print(
            f"  {lab}: agreement {c['agreement']:.3f} ({c['both']} samples both, {c['a']} {a}, {c['b']} {b})"
        )


@label_app.command("merge")
@friendly
def label_merge(
    a: Annotated[str, typer.Argument(help="The first annotator's name.")],
    b: Annotated[str, typer.Argument(help="The second annotator's name.")],
    labels: LabelsDir,
    log: LogId,
    rule: Annotated[
        str, typer.Option(help="Where they disagree: prefer-a, prefer-b or disputed.")
    ] = "disputed",
    into: Annotated[str, typer.Option(help="The annotator name the consensus is saved under.")] = "consensus",
    rate: SampleRate = 100.0,
) -> None:
    """A consensus of two annotators: agreement kept, disagreement by the rule; saved as a new version."""
    from dataclasses import replace

    from .labeling import LabelStore
    from .labeling.agreement import merge

    store = LabelStore(labels)
    docs = _saved_labels(store, log, (a, b))
    merged = merge(docs[0].segments, docs[1].segments, rule, rate, into)
    current = store.load(log, into)
    saved = store.save(
        replace(current, segments=tuple(merged), label_set=docs[0].label_set),
        note=f"merge of {a} and {b} ({rule})",
    )
    err.print(f"saved {len(merged)} segments as {into}, version {saved.version}", markup=False)


@label_app.command("export")
@friendly
def label_export(
    annotator: Annotated[str, typer.Argument(help="Whose labels.")],
    out: Annotated[Path, typer.Argument(help="The CSV file to write.")],
    labels: LabelsDir,
    log: LogId,
    origin_ns: Annotated[int, typer.Option(help="Log time (ns) written as 0 s (the log's start).")] = 0,
    fmt: LabelFormat = "csv",
) -> None:
    """Write one annotator's segments as CSV (start_s, end_s, label, ...) or a Label Studio task."""
    from .labeling import LabelStore
    from .labeling.interchange import write_segments_csv
    from .labeling.label_studio import write_label_studio

    if fmt not in ("csv", "label-studio"):
        raise ValueError(f"--format must be csv or label-studio, not {fmt!r}")
    (doc,) = _saved_labels(LabelStore(labels), log, (annotator,))
    if fmt == "csv":
        write_segments_csv(list(doc.segments), out, origin_ns)
    else:
        write_label_studio(doc, out, origin_ns)
    err.print(f"wrote {len(doc.segments)} segments to {out}", markup=False)


@label_app.command("import")
@friendly
def label_import(
    annotator: Annotated[str, typer.Argument(help="Whose labels they become.")],
    src: Annotated[
        Path, typer.Argument(help="A CSV (start_s, end_s, label, ...) or a Label Studio JSON file.")
    ],
    labels: LabelsDir,
    log: LogId,
    origin_ns: Annotated[
        int | None,
        typer.Option(
            help="Log time (ns) that 0 s in the file stands for (default 0; Label Studio: its own)."
        ),
    ] = None,
    label_set: Annotated[str | None, typer.Option(help="Check the labels against this label set.")] = None,
    fmt: LabelFormat = "csv",
) -> None:
    """Add a CSV or Label Studio file of segments to the store as a new version of one annotator's labels."""
    from dataclasses import replace

    from .labeling import LabelStore, get_label_set, validate
    from .labeling.interchange import read_segments_csv
    from .labeling.label_studio import read_label_studio

    if fmt == "csv":
        pairs = [(s, False) for s in read_segments_csv(src, origin_ns or 0)]
    elif fmt == "label-studio":
        pairs = read_label_studio(src, log, origin_ns)
    else:
        raise ValueError(f"--format must be csv or label-studio, not {fmt!r}")
    segs = [replace(s, annotator=annotator) for s, _ in pairs]
    problems = validate(segs, get_label_set(label_set) if label_set else None)
    if problems:
        raise ValueError(
            f"{src}: {problems[0]}" + (f" (and {len(problems) - 1} more)" if len(problems) > 1 else "")
        )
    store = LabelStore(labels)
    saved = store.save(
        replace(
            store.load(log, annotator),
            segments=tuple(segs),
            suggested=tuple(f for _, f in pairs),
            label_set=label_set or "",
        ),
        note=f"import of {src.name}",
    )
    err.print(f"imported {len(segs)} segments as {annotator}, version {saved.version}", markup=False)


@label_app.command("suggest")
@friendly
def label_suggest(
    log: PathArg,
    labels: LabelsDir,
    annotator: AnnotatorOpt,
    source: Annotated[str, typer.Option("--from", help="ground-truth, run or changepoints.")],
    of: Annotated[
        str, typer.Option(help="--from ground-truth: whose segments in the log ('*': everyone's).")
    ] = "ground-truth",
    run_dir: Annotated[Path | None, typer.Option("--run", help="--from run: a run directory.")] = None,
    stream: Annotated[str, typer.Option(help="--from run: the stream of class indices.")] = "debug/pattern",
    column: Annotated[str | None, typer.Option(help="--from run: its column (if it has several).")] = None,
    classes: Annotated[
        str | None,
        typer.Option(help="--from run: class names by index, e.g. WH,CD,CP (default: the label set)."),
    ] = None,
    streams: Annotated[
        str | None,
        typer.Option(help="--from changepoints: streams or stream:column, comma-separated."),
    ] = None,
    method: Annotated[str, typer.Option(help="--from changepoints: pelt or binseg.")] = "pelt",
    model: Annotated[
        str, typer.Option(help="--from changepoints: ruptures cost (l2, l1, rbf, normal).")
    ] = "l2",
    rate: Annotated[float, typer.Option(help="--from changepoints: resampling rate (Hz).")] = 20.0,
    penalty: Annotated[
        float | None, typer.Option(help="--from changepoints: penalty (default 3 d ln n).")
    ] = None,
    n_bkps: Annotated[int | None, typer.Option(help="--from changepoints with binseg: this many.")] = None,
    label: Annotated[
        str | None,
        typer.Option(help="--from changepoints: labels cycled over the segments (default: the label set's)."),
    ] = None,
    min_s: Annotated[
        float | None,
        typer.Option(help="Drop suggestions shorter than this (s); default 0, changepoints 0.5."),
    ] = None,
    label_set: Annotated[
        str | None, typer.Option(help="The label set (default: the annotator's, else comanipulation).")
    ] = None,
) -> None:
    """Pre-label a log from its ground truth, a run's predictions or change points; saved as suggestions."""
    from .labeling import LabelStore, get_label_set, validate
    from .labeling import suggest as sg
    from .readers import open_log

    if source not in sg.SOURCES:
        raise ValueError(f"--from must be one of {', '.join(sg.SOURCES)}, not {source!r}")
    data = open_log(log)
    store, log_id = LabelStore(labels), _log_id(data, log)
    current = store.load(log_id, annotator)
    set_name = label_set or current.label_set or "comanipulation"
    chosen_set = get_label_set(set_name)
    names = chosen_set.names
    if source == "ground-truth":
        segs = sg.from_log_segments(data, of)
        segs = [s for s in segs if s.end_ns - s.start_ns >= (min_s or 0.0) * 1e9]
    elif source == "run":
        if run_dir is None:
            raise ValueError("--from run needs --run DIR")
        idx = sg.run_stream(run_dir, stream, log, log_id)
        segs = sg.from_index_stream(idx, _names(classes) or names, column, min_s or 0.0, data.end_ns)
    else:
        segs = sg.from_changepoints(
            data,
            _names(streams),
            _names(label) or names,
            method=method,
            model=model,
            rate_hz=rate,
            penalty=penalty,
            n_bkps=n_bkps,
            min_s=0.5 if min_s is None else min_s,
        )
    problems = validate(segs, chosen_set)
    if problems:
        raise ValueError(f"suggestions from {source}: {problems[0]}")
    doc = sg.add_suggestions(current, segs, set_name)
    saved = store.save(doc, note=f"suggest from {source}")
    err.print(
        f"saved {sum(sg.flags(saved))} suggestions for {annotator} of {log_id}, version {saved.version}; "
        "accept them with `replay label accept`",
        markup=False,
    )


@label_app.command("accept")
@friendly
def label_accept(
    log: Annotated[str, typer.Argument(help="A log file (its log_id is used) or a log id.")],
    labels: LabelsDir,
    annotator: AnnotatorOpt,
    all_: Annotated[bool, typer.Option("--all", help="Accept every suggestion.")] = False,
    index: Annotated[
        list[int] | None, typer.Option(help="Accept the segment with this index (repeatable).")
    ] = None,
) -> None:
    """Accept suggestions: their flag is cleared, saved as a new version."""
    from .labeling import LabelStore
    from .labeling.suggest import accept, flags

    if all_ == bool(index):
        raise ValueError("give --all or --index (not both)")
    log_id = log
    if Path(log).exists():
        from .readers import open_log

        log_id = _log_id(open_log(Path(log)), Path(log))
    store = LabelStore(labels)
    (doc,) = _saved_labels(store, log_id, (annotator,))
    before = sum(flags(doc))
    if not before:
        raise ValueError(f"labels of {log_id} by {annotator}: no suggestions to accept")
    new = accept(doc, None if all_ else index)
    saved = store.save(new, note="accept " + ("all" if all_ else ", ".join(map(str, index or []))))
    err.print(
        f"accepted {before - sum(flags(saved))} suggestions of {annotator}, version {saved.version}",
        markup=False,
    )


@label_app.command("view")
@friendly
def label_view(
    log: PathArg,
    labels: LabelsDir,
    out: Annotated[Path, typer.Option(help="The .rrd file to write.")],
    annotators: Annotated[
        str | None, typer.Option(help="Comma-separated annotators (default: all in the store).")
    ] = None,
    pair: Annotated[
        str | None, typer.Option(help="A,B: whose disagreement to show (default: the first two).")
    ] = None,
    rate: SampleRate = 100.0,
) -> None:
    """A rerun recording of the log with each annotator's labels and where two of them disagree."""
    from .labeling import LabelStore
    from .labeling.views import labels_to_rrd
    from .readers import open_log

    data = open_log(log)
    store, log_id = LabelStore(labels), _log_id(data, log)
    docs = _saved_labels(store, log_id, tuple(_names(annotators) or store.annotators(log_id)))
    two = _names(pair)
    if pair is not None and len(two) != 2:
        raise ValueError(f"--pair takes two annotators, A,B, not {pair!r}")
    labels_to_rrd(data, docs, out, (two[0], two[1]) if two else None, rate)
    err.print(
        f"wrote {out}: labels of {log_id} by {', '.join(d.annotator for d in docs) or 'nobody'}", markup=False
    )


@label_app.command("serve")
@friendly
def label_serve(
    logs: Annotated[list[Path], typer.Argument(help="The logs to label (the page names them by position).")],
    labels: LabelsDir,
    annotator: Annotated[str, typer.Option(help="Whose labels the page edits (the name in the store).")],
    host: Annotated[
        str, typer.Option(help="Address to listen on; any but loopback needs the printed token.")
    ] = "127.0.0.1",
    port: Annotated[int, typer.Option(help="Port to listen on (0: any free port).")] = 8765,
    label_set: Annotated[
        str, typer.Option(help="Label set for logs whose metadata 'scenario' names none.")
    ] = "comanipulation",
    stream: Annotated[
        list[str] | None, typer.Option("--stream", help="Another plot: NAME or NAME:col,col (repeatable).")
    ] = None,
) -> None:
    """The labelling web page: plots, a top view, segments by keyboard; Ctrl-C stops it."""
    from .labeling.logview import parse_stream_option
    from .labeling.server import make_server

    panels = [parse_stream_option(s) for s in stream or []]
    srv = make_server(list(logs), labels, annotator, host, port, label_set, panels)
    print(f"labelling {len(logs)} log(s) as {annotator}: open {srv.url}", flush=True)
    try:
        srv.serve_forever()
    except KeyboardInterrupt:
        err.print("stopped", markup=False)
    finally:
        srv.server_close()


def entry() -> None:  # pragma: no cover - console script shim
    sys.exit(app())
