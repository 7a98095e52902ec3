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

from . import __version__
from .readers import LogReadError

app = typer.Typer(
    name="replay",
    help="hrc-replay: offline log replay and evaluation for human-robot collaboration research.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
err = Console(stderr=True, highlight=False, soft_wrap=True)

EXIT_BAD_INPUT = 2


def friendly(fn: Callable[..., Any]) -> Callable[..., Any]:
    """Bad input becomes one line and exit status 2, never a traceback."""

    @wraps(fn)
    def run(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except LogReadError as exc:
            err.print(f"error: {exc}", markup=False)
            raise typer.Exit(EXIT_BAD_INPUT) from None
        except (ValueError, FileNotFoundError) as exc:
            err.print(f"error: {exc}", markup=False)
            raise typer.Exit(EXIT_BAD_INPUT) from None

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
) -> None:
    """hrc-replay: offline log replay and evaluation for human-robot collaboration research."""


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
) -> None:
    """Convert a log to MCAP (ROS2 profile), a ROS1 bag, a ROS2 bag or Parquet."""
    from .readers import open_log
    from .readers.writers import FORMATS, format_from_suffix, write_log

    fmt = fmt or format_from_suffix(dst)
    if fmt not in FORMATS:
        raise ValueError(f"--format must be one of {', '.join(FORMATS)}, not {fmt!r}")
    if dst.resolve() == src.resolve():
        raise ValueError(f"{dst}: the output would overwrite the input")
    log = open_log(src, mapping=mapping, salvage=salvage)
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
) -> None:
    """Benchmarks: reader and engine speed, sweep speed-up on Dask, peak memory on a long log."""
    from .bench import run_benchmarks

    result = run_benchmarks(
        duration_s=duration_s,
        repeats=repeats,
        memory_hours=memory_hours,
        progress=not json_out,
        sweep_jobs=sweep_jobs,
        sweep_repeats=sweep_repeats,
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
    """Synthesise logs of a scenario (scenarios: reaching)."""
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


@app.command()
@friendly
def run(
    log: PathArg,
    pipeline: Annotated[str, typer.Option("--pipeline", "-p", help="A name from `replay pipelines`.")],
    out: Annotated[Path, typer.Option(help="Directory for outputs.parquet and manifest.json.")],
    seed: Annotated[int, typer.Option(help="Seed of the run's random generator.")] = 0,
    rate: Annotated[float, typer.Option(help="Tick rate of the virtual clock (Hz).")] = 100.0,
    mapping: MappingOpt = None,
) -> None:
    """Replay a log through a pipeline (open loop) and save the run with its manifest."""
    from .engine import run_open_loop
    from .pipelines import make_pipeline
    from .readers import open_log
    from .run import save_run

    pipe = make_pipeline(pipeline)
    data = open_log(log, mapping=mapping)
    result = run_open_loop(data, pipe, rate_hz=rate, seed=seed)
    manifest = save_run(result, out, inputs=[log] + ([mapping] if mapping else []))
    err.print(f"wrote {out}: {len(result.outputs['intent/probs'])} ticks; manifest {manifest}", markup=False)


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
) -> None:
    """Write a rerun recording (.rrd) of a log or a run, with a default layout."""
    from .readers import open_log
    from .run import load_run
    from .viz import log_to_rrd, run_to_rrd

    if path.is_dir() and (path / "manifest.json").is_file():
        result = load_run(path, log)
        run_to_rrd(result, out)
    else:
        log_to_rrd(open_log(path), out, robot=robot)
    err.print(f"wrote {out}", markup=False)


@app.command()
@friendly
def features(
    logs: Annotated[list[str], typer.Argument(help="Logs, directories of logs, or globs.")],
    out: Annotated[Path, typer.Option(help="The table to write: .parquet or .csv.")],
    per: Annotated[str, typer.Option(help="One row per tick, window or segment.")] = "window",
    window_s: Annotated[float, typer.Option(help="Window length for --per window (s).")] = 0.16,
    rate: Annotated[float, typer.Option(help="Control rate at which features are taken (Hz).")] = 125.0,
    labels: Annotated[
        Path | None, typer.Option(help="A label store: take segments from it instead of the log's own.")
    ] = None,
    annotator: Annotated[str, typer.Option(help="Whose labels, with --labels.")] = "",
) -> None:
    """Build a labelled table of haptic features (per tick, window or label segment) from logs."""
    import pandas as pd

    from .atomic import atomic_path
    from .features import feature_table
    from .readers import open_log
    from .report.compare import find_logs

    if out.suffix not in (".parquet", ".csv"):
        raise ValueError(f"{out}: the table must be .parquet or .csv")
    if labels is not None and not annotator:
        raise ValueError("--labels needs --annotator (whose labels to use)")
    paths = [p for spec in logs for p in find_logs(spec)]
    tables = []
    for path in paths:
        log = open_log(path)
        segments = None
        if labels is not None:
            from .labeling import LabelStore

            log_id = str(log.metadata.get("log_id") or path.stem)
            (doc,) = _saved_labels(LabelStore(labels), log_id, (annotator,))
            segments = doc.segments
        tables.append(feature_table(log, rate, per, window_s, segments))
    table = pd.concat(tables, ignore_index=True)
    with atomic_path(out) as tmp:
        table.to_parquet(tmp, index=False) if out.suffix == ".parquet" else table.to_csv(tmp, index=False)
    counts = ", ".join(f"{k or '(none)'} {v}" for k, v in sorted(table.label.value_counts().items()))
    err.print(f"wrote {out}: {len(table)} rows from {len(paths)} logs; labels: {counts}", markup=False)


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
        str | None, typer.Option(help="Run a study's whole design (see `replay presets`).")
    ] = None,
    participants: Annotated[int | None, typer.Option(help="With --preset: fewer participants.")] = None,
    trials: Annotated[int | None, typer.Option(help="With --preset: fewer trials.")] = None,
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
) -> None:
    """Every log against every pipeline with the same seeds; metrics, statistics and a report."""
    from .report import find_logs, run_comparison, run_preset
    from .report.compare import attach_questionnaire

    if questionnaire is not None:  # checked and stored first, so that the report includes it
        attach_questionnaire(out, questionnaire, scales)

    if executor not in ("serial", "dask"):
        raise ValueError(f"--executor must be serial or dask, not {executor!r}")
    if preset:
        md, page = run_preset(preset, out, participants, trials, executor, workers, scheduler)
    else:
        if not logs or not pipelines:
            raise ValueError("compare needs --logs and --pipelines (or --preset)")
        design = {"scenario": scenario or ""}
        names = [p.strip() for p in pipelines.split(",") if p.strip()]
        md, page = run_comparison(
            find_logs(logs), names, out, seeds, closed_loop, executor, workers, scheduler, design
        )
    err.print(f"wrote {md} and {page}", markup=False)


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
def presets() -> None:
    """The study presets `replay compare --preset` knows, with their designs."""
    from .report import PRESETS

    for p in PRESETS.values():
        loop = "closed loop" if p.closed_loop else "open loop"
        print(
            f"{p.name}: {p.summary}; {p.participants} participants x {p.trials} trials, "
            f"{', '.join(p.pipelines)}, {loop}"
        )


LabelsDir = Annotated[Path, typer.Option(help="The label store's directory.")]
LogId = Annotated[str, typer.Option(help="The log id whose labels are meant.")]
SampleRate = Annotated[float, typer.Option(help="Samples per second at which labels are compared.")]

label_app = typer.Typer(
    help="Label segments of logs: agreement, merging, CSV import and export.", no_args_is_help=True
)
app.add_typer(label_app, name="label")


def _saved_labels(store, log: str, annotators: tuple[str, ...]) -> list:
    """Each annotator's current labels of ``log``; an error names one who has none."""
    docs = [store.load(log, name) for name in annotators]
    for d in docs:
        if d.version == 0:
            raise ValueError(f"{store.root}: no labels of {log} by {d.annotator}")
    return docs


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
) -> None:
    """Write one annotator's segments as CSV (start_s, end_s, label, annotator, confidence, note)."""
    from .labeling import LabelStore
    from .labeling.interchange import write_segments_csv

    (doc,) = _saved_labels(LabelStore(labels), log, (annotator,))
    write_segments_csv(list(doc.segments), out, origin_ns)
    err.print(f"wrote {len(doc.segments)} segments to {out}", markup=False)


@label_app.command("import")
@friendly
def label_import(
    annotator: Annotated[str, typer.Argument(help="Whose labels they become.")],
    src: Annotated[Path, typer.Argument(help="A CSV of segments (start_s, end_s, label, ...).")],
    labels: LabelsDir,
    log: LogId,
    origin_ns: Annotated[int, typer.Option(help="Log time (ns) that 0 s in the file stands for.")] = 0,
    label_set: Annotated[str | None, typer.Option(help="Check the labels against this label set.")] = None,
) -> None:
    """Add a CSV of segments to the store as a new version of one annotator's labels."""
    from dataclasses import replace

    from .labeling import LABEL_SETS, LabelStore, validate
    from .labeling.interchange import read_segments_csv

    segs = [replace(s, annotator=annotator) for s in read_segments_csv(src, origin_ns)]
    if label_set is not None and label_set not in LABEL_SETS:
        raise ValueError(f"unknown label set {label_set!r}; known: {', '.join(LABEL_SETS)}")
    problems = validate(segs, LABEL_SETS.get(label_set or ""))
    if problems:
        raise ValueError(
            f"{src}: {problems[0]}" + (f" (and {len(problems) - 1} more)" if len(problems) > 1 else "")
        )
    store = LabelStore(labels)
    saved = store.save(
        replace(store.load(log, annotator), segments=tuple(segs), label_set=label_set or ""),
        note=f"import of {src.name}",
    )
    err.print(f"imported {len(segs)} segments as {annotator}, version {saved.version}", markup=False)


def entry() -> None:  # pragma: no cover - console script shim
    sys.exit(app())
