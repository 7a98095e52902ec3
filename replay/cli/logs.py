"""Commands on log files: ``inspect``, ``convert``, ``view``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from .common import Commands, MappingOpt, PathArg, _log_id, err

commands = Commands()


@commands.command()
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
    from ..readers import inspect_log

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


@commands.command()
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
    from ..readers import open_log
    from ..readers.writers import FORMATS, format_from_suffix, write_log

    fmt = fmt or format_from_suffix(dst)
    if fmt not in FORMATS:
        raise ValueError(f"--format must be one of {', '.join(FORMATS)}, not {fmt!r}")
    if dst.resolve() == src.resolve():
        raise ValueError(f"{dst}: the output would overwrite the input")
    if labels is not None and fmt != "mcap":
        raise ValueError(f"--labels: only MCAP output has a label channel, not {fmt}")
    log = open_log(src, mapping=mapping, salvage=salvage)
    if labels is not None:
        from ..labeling import LabelStore
        from ..labeling.label_channel import write_mcap_with_labels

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


@commands.command()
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
    from ..prepare import prepare_log
    from ..run import load_run
    from ..viz import log_to_rrd, run_to_rrd

    if path.is_dir() and (path / "manifest.json").is_file():
        result = load_run(path, log)
        run_to_rrd(result, out)
    else:
        log_to_rrd(prepare_log(path, mapping).log, out, robot=robot)
    err.print(f"wrote {out}", markup=False)


@commands.command()
def recover(
    src: Annotated[Path, typer.Argument(help="The damaged log (MCAP, ROS1 bag or ROS2 bag).")],
    dst: Annotated[Path, typer.Argument(help="Where to write the recovered log (never IN).")],
    fmt: Annotated[
        str | None,
        typer.Option(
            "--format", "-f", help="mcap, ros1, ros2 or parquet (default: DST's suffix, else mcap)."
        ),
    ] = None,
    mapping: MappingOpt = None,
) -> None:
    """Write a valid, fully indexed log from a damaged one: everything readable, and say what was lost."""
    from ..readers.recover import recover as run_recover

    r = run_recover(src, dst, fmt, mapping)
    for name, n in r.samples.items():
        err.print(f"recovered {name}: {n} samples", markup=False)
    for w in r.notes:
        err.print(f"warning: {w}", markup=False)
    for w in r.lost:
        err.print(f"lost: {w}", markup=False)
    err.print(
        f"wrote {r.dst} ({r.fmt}): {len(r.samples)} streams, {r.total} samples, {r.events} events;"
        f" {len(r.lost)} damaged parts lost",
        markup=False,
    )
