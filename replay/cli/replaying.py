"""Commands that make and replay logs: ``demo``, ``synth``, ``pipelines``, ``run``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console

from ..plugins import load_plugins
from .common import Commands, MappingOpt, PathArg, err

commands = Commands()


@commands.command()
def demo(
    out: Annotated[Path, typer.Option(help="Directory for everything the demo writes.")] = Path("demo-out"),
    name: Annotated[
        str | None,
        typer.Option("--name", help="Which demo (entry-point group hrc_replay.demos); default the only one."),
    ] = None,
) -> None:
    """The main job on the bundled fixtures: replay the baseline pipelines, tables, report, .rrd files."""
    from ..study_run import run_demo

    for line in run_demo(out, name):
        print(line)


@commands.command()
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
    """Synthesise logs of a scenario (a name from the list below, or a spec: my_task.py:scenario);
    each study's conditions are in its page of the docs."""
    from rich.progress import track

    from ..readers.writers import FORMATS, write_log
    from ..scenarios import synthesize_logs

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


def _scenario_names() -> str:
    """The installed scenarios' names, read from the entry points (no study is imported)."""
    from ..scenarios import REGISTRY

    return ", ".join(REGISTRY.names())


synth.__doc__ = f"{synth.__doc__}\n\n    Scenarios: {_scenario_names()}."


@commands.command("pipelines")
def list_pipelines(
    json_out: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """The registered pipelines, with the streams each reads and its parameters."""
    from ..pipelines import pipelines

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


@commands.command()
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
    closed_loop: Annotated[
        bool,
        typer.Option(
            "--closed-loop",
            help="Continue the log in its scenario's world against the pipeline (see --from, --partner).",
        ),
    ] = False,
    from_s: Annotated[
        float | None,
        typer.Option(
            "--from",
            help="With --closed-loop: replay the recording for S seconds (the recorded robot), then hand "
            "over to the world rebuilt from the log at S. Without --from and --partner, the log's "
            "synthetic participant is re-simulated from the start.",
        ),
    ] = None,
    partner: Annotated[
        Path | None,
        typer.Option(
            help="With --closed-loop: the partner file (replay fit-partner) whose fitted person continues "
            "the log; default the scenario's own simulated participant."
        ),
    ] = None,
    scenario: Annotated[
        str,
        typer.Option(
            help="With --closed-loop: the scenario (a name or spec, my_task.py:scenario) whose world "
            "continues the log; default the one the log names."
        ),
    ] = "",
) -> None:
    """Replay a log through a pipeline (open loop) and save the run with its manifest; with
    --closed-loop, re-simulate it, or replay it up to --from S and hand over to the closed loop."""
    from ..batch import Job, replay_job, save_job
    from ..pipelines import find_pipeline

    find_pipeline(pipeline)  # a misspelt name or spec is reported as given, before it is made absolute
    if (from_s is not None or partner is not None or scenario) and not closed_loop:
        raise ValueError("--from, --partner and --scenario go with --closed-loop")
    if partner is not None and not partner.is_file():
        raise FileNotFoundError(f"{partner}: no such partner file (write one with `replay fit-partner`)")
    job = Job(
        str(log),
        pipeline,
        seed,
        rate or 0.0,
        tuple(_pipeline_params(param).items()),
        mode="closed" if closed_loop else "open",
        plugins=load_plugins(),
        mapping=str(mapping or ""),
        scenario=scenario,
        from_s=from_s,
        partner=str(partner or ""),
    )
    result = replay_job(job)
    manifest = save_job(result, job, out)
    ticks = len(result.outputs["intent/probs"])
    handed = result.outputs.metadata.get("hand_over_s")
    at = f", handed over at {handed:.3f} s" if handed is not None else ""
    err.print(f"wrote {out}: {ticks} ticks{at}; manifest {manifest}", markup=False)


def _pipeline_params(items: list[str] | None) -> dict[str, Any]:
    from ..pipelines import parse_params

    return parse_params(items or [])


@commands.command("fit-partner")
def fit_partner_command(
    logs: Annotated[list[Path], typer.Argument(help="Recorded trials (files or directories of logs).")],
    out: Annotated[Path, typer.Option(help="The TOML file the fitted parameters go to.")],
    scenario: Annotated[
        str, typer.Option(help="The scenario whose partner model is fitted; default the one the logs name.")
    ] = "",
) -> None:
    """Fit a scenario's simulated person to recorded trials, per participant: each parameter with its
    standard error, and the fit's quality (residuals, held-out trials)."""
    from ..atomic import write_text_atomic
    from ..partner_fit import fit_partner, to_toml
    from ..report.compare import find_logs

    paths = [p for spec in logs for p in find_logs(spec)]
    fit = fit_partner(paths, scenario)
    write_text_atomic(out, to_toml(fit))
    n = sum(p.trials for p in fit.participants)
    err.print(f"wrote {out}: {fit.scenario}, {len(fit.participants)} participants, {n} trials", markup=False)


@commands.command("fidelity")
def fidelity_command(
    logs: Annotated[list[Path], typer.Argument(help="Recorded trials (files or directories of logs).")],
    pipeline: Annotated[
        str,
        typer.Option(
            "--pipeline",
            "-p",
            help="The controller that drove the recorded robot (a name or spec); default the one the "
            "scenario names for its synthesised logs (`still` for reaching).",
        ),
    ] = "",
    partner: Annotated[
        Path | None,
        typer.Option(
            help="The partner file (replay fit-partner); default the scenario's own simulated person."
        ),
    ] = None,
    from_s: Annotated[
        float, typer.Option("--from", help="Hand over at S seconds (0: re-simulate it all).")
    ] = 0.0,
    seed: Annotated[int, typer.Option(help="Seed of the re-simulation.")] = 0,
    scenario: Annotated[
        str,
        typer.Option(
            help="The scenario (a name or spec) that re-simulates the logs; default the one they name."
        ),
    ] = "",
    out: Annotated[
        Path | None, typer.Option(help="A JSON file for every log's figures and the summary.")
    ] = None,
    json_out: Annotated[bool, typer.Option("--json", help="Print the JSON instead of a table.")] = False,
) -> None:
    """Replay fidelity: re-simulate each recording with the controller that drove it (--pipeline) and
    its fitted person, and compare with the recording: each stream's RMS error, the duration, and
    the metrics."""
    from rich.progress import track

    from ..atomic import write_text_atomic
    from ..fidelity import fidelity_summary, replay_fidelity
    from ..report.compare import find_logs

    if partner is not None and not partner.is_file():
        raise FileNotFoundError(f"{partner}: no such partner file (write one with `replay fit-partner`)")
    paths = [p for spec in logs for p in find_logs(spec)]
    rows = [
        replay_fidelity(p, pipeline, partner, from_s, seed=seed, scenario=scenario)
        for p in track(paths, description="re-simulating", console=err, transient=True)
    ]
    result = {"logs": rows, "summary": fidelity_summary(rows)}
    text = json.dumps(result, indent=1, sort_keys=True, default=float) + "\n"
    if out is not None:
        write_text_atomic(out, text)
    if json_out:
        print(text, end="")
        return
    from rich.table import Table

    for scen, s in result["summary"].items():
        t = Table("figure", "median over logs", title=f"{scen}: {s['logs']} logs, hand-over at {from_s} s")
        for k, v in s["stream_rms"].items():
            t.add_row(f"{k} RMS error", f"{v:.4g}")
        t.add_row("duration |error| (s)", f"{s['duration_abs_err_s']:.3g}")
        for k, v in s["metric_abs_diff"].items():
            t.add_row(f"{k} |re-simulated - recorded|", f"{v:.4g}")
        Console().print(t)
