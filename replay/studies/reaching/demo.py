"""``replay demo``: the main job on the bundled fixtures.

1. Log I/O: every fixture log is converted to every format and read back (must be equal).
2. Open loop: each reaching fixture is replayed through the baseline pipelines
   (``nearest-goal``, ``complementary-goal``); each run is saved with its manifest.
3. Closed loop: the reaching world is re-simulated against each pipeline for a few
   synthetic participants.
4. Results: one row per run (``results.csv``); the comparison report of the open-loop runs
   (``report.md`` / ``report.html``, built by ``replay.report`` exactly as ``replay compare``
   builds one, from ``metrics.parquet`` and ``design.json``) and of the closed-loop runs
   (``closed/``); rerun recordings of the first fixture's runs (``rrd/``).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pandas as pd

from replay.atomic import write_text_atomic
from replay.engine import run_closed_loop, run_open_loop
from replay.metrics import evaluate
from replay.pipelines import make_pipeline
from replay.readers import open_log
from replay.readers.writers import FORMATS, write_log
from replay.run import Run, save_run

FIXTURES = Path(__file__).resolve().parents[3] / "fixtures"  # the repository's fixtures/
SUFFIX = {"mcap": ".mcap", "ros1": ".bag", "ros2": "", "parquet": ".parquet"}
PIPELINES = ("nearest-goal", "complementary-goal")
INTENT = ["goal_accuracy", "time_to_settle", "conflict_fraction"]


def fixture_logs(root: Path = FIXTURES) -> list[Path]:
    """The bundled fixture logs (one file, or bag directory, each), sorted by name."""
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: the fixtures directory is missing")
    return sorted(p for p in root.rglob("*") if p.suffix in (".mcap", ".bag", ".parquet", ".csv"))


def outcome(run: Run) -> dict:
    """One wide row per run: who and what, and the intent metrics (see ``replay.metrics.intent``)."""
    from replay.metrics import evaluate

    row = {
        "log_id": run.log_id,
        "pipeline": run.config.pipeline,
        "mode": run.config.mode,
        "seed": run.config.seed,
        "ticks": len(run.outputs["intent/goal"]) if "intent/goal" in run.outputs else 0,
    }
    for r in evaluate(run, INTENT):
        row[r["metric"]] = r["value"]
    return row


def _io_round(out: Path) -> Iterator[str]:
    for src in fixture_logs():
        log = open_log(src)
        for fmt in FORMATS:
            dst = out / "formats" / f"{src.stem}-{fmt}{SUFFIX[fmt]}"
            write_log(log, dst, fmt)
            if open_log(dst) != log:
                raise RuntimeError(f"{dst}: reading back did not give the log that was written")
        formats = ", ".join(FORMATS)
        yield f"log I/O  {src.name}: {len(log.streams)} streams; {formats} written and read back equal"


def run_demo(out: Path, seed: int = 0) -> Iterator[str]:
    from .scenario import DEFAULT_OBJECTS, ROBOT_HOME, ReachingHuman, ReachingWorld

    out.mkdir(parents=True, exist_ok=True)
    yield from _io_round(out)
    rows, first = [], None
    long: dict[str, list[dict]] = {"open": [], "closed": []}  # the metrics tables of the two reports
    sources = [p for p in fixture_logs() if "reaching" in p.name]
    for src in sources:
        log = open_log(src)
        for name in PIPELINES:
            run = run_open_loop(log, make_pipeline(name), rate_hz=100.0, seed=seed)
            save_run(run, out / "runs" / run.log_id / name, inputs=[src])
            rows.append(outcome(run))
            long["open"] += evaluate(run, INTENT)
            if first is None or first[0] == run.log_id:
                first = (run.log_id, first[1] + [run] if first else [run])
        yield f"open loop {src.name}: {', '.join(PIPELINES)}"
    scenario = {"objects": {k: list(v) for k, v in DEFAULT_OBJECTS.items()}, "robot_home": list(ROBOT_HOME)}
    for participant in (1, 2, 3):
        for name in PIPELINES:
            meta = {
                "log_id": f"closed-p{participant:02d}",
                "scenario": "reaching",
                "participant": participant,
            }
            run = run_closed_loop(
                ReachingWorld(),
                ReachingHuman(participant, seed),
                make_pipeline(name),
                scenario,
                rate_hz=100.0,
                seed=seed,
                max_s=10.0,
                metadata=meta,
            )
            save_run(run, out / "runs" / run.log_id / name)
            rows.append(outcome(run))
            long["closed"] += evaluate(run, INTENT)
        yield f"closed loop participant {participant}: {', '.join(PIPELINES)}"
    table = pd.DataFrame(rows)
    write_text_atomic(out / "results.csv", table.to_csv(index=False))
    rrds = _recordings(out, first[1] if first else [])
    _report(out, long["open"], "open", sources, rrds)
    _report(out / "closed", long["closed"], "closed", [], [])
    yield (
        f"results: {out / 'results.csv'} ({len(table)} runs); report: {out / 'report.md'} "
        f"(closed loop: {out / 'closed' / 'report.md'})"
    )
    for r in rrds:
        yield f"recording: {r}"


def _recordings(out: Path, runs: list[Run]) -> list[Path]:
    try:
        from replay.viz import run_to_rrd
    except ImportError:  # the viewer module is optional for the demo's tables
        return []
    paths = []
    for run in runs:
        path = out / "rrd" / f"{run.log_id}-{run.config.pipeline}.rrd"
        path.parent.mkdir(parents=True, exist_ok=True)
        run_to_rrd(run, path)
        paths.append(path)
    return paths


def _report(out: Path, rows: list[dict], mode: str, sources: list[Path], rrds: list[Path]) -> None:
    """A comparison report of ``rows`` (the long metrics table of one loop), built by the same
    machinery as ``replay compare``: ``metrics.parquet``, ``design.json``, then ``build_report``."""
    import json

    from replay import __version__
    from replay.metrics import write_metrics
    from replay.report import build_report
    from replay.run import sha256_file, size_bytes

    write_metrics(rows, out)
    df = pd.DataFrame(rows)
    other = "closed/report.md" if mode == "open" else "../report.md"
    design = {
        "scenario": "reaching",
        "pipelines": list(PIPELINES),
        "seeds": [0],
        "mode": mode,
        "n_logs": int(df["log_id"].nunique()),
        "participants": sorted({str(x) for x in df["participant"].dropna()}),
        "notes": [
            "The demo: the baseline pipelines over the bundled reaching fixtures (open loop), and "
            "re-simulated in the reaching world against three synthetic participants (closed loop).",
            f"The {'closed' if mode == 'open' else 'open'}-loop report: {other}. Per run: results.csv "
            "and runs/<log_id>/<pipeline>/ in the demo's folder.",
        ],
        "recordings": [str(p.relative_to(out)) for p in rrds],
        "provenance": {
            "package": f"hrc-replay {__version__}",
            "command": "replay demo",
            "inputs": {p.name: sha256_file(p) for p in sources},
            "input_sizes": {p.name: size_bytes(p) for p in sources},
        },
    }
    write_text_atomic(out / "design.json", json.dumps(design, indent=2, sort_keys=True) + "\n")
    build_report(out)


__all__ = ["run_demo", "outcome", "fixture_logs"]
