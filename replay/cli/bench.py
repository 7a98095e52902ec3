"""``replay bench``: the benchmarks, with each study's section from its plugin."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from ..atomic import write_text_atomic
from .common import Commands

commands = Commands()


@commands.command()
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
    skip: Annotated[
        list[str] | None,
        typer.Option(
            "--skip",
            help="A section to leave out (repeatable): a study's (a name from group hrc_replay.bench) or "
            "'handover' (fitted partners and hand-over runs).",
        ),
    ] = None,
) -> None:
    """Benchmarks: reader and engine speed, sweep speed-up on Dask, each study's section (its
    pipelines against real time), peak memory on a long log."""
    from ..bench import run_benchmarks

    result = run_benchmarks(
        duration_s=duration_s,
        repeats=repeats,
        memory_hours=memory_hours,
        progress=not json_out,
        sweep_jobs=sweep_jobs,
        sweep_repeats=sweep_repeats,
        skip=tuple(skip or ()),
    )
    text = json.dumps(result, indent=2, sort_keys=True)
    if out:
        write_text_atomic(out, text + "\n")
    if json_out:
        print(text)
    else:
        from ..bench import summary_lines

        for line in summary_lines(result):
            print(line)
