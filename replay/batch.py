"""Sweeps: many (log × pipeline × seed) open-loop jobs, run serially or on a Dask cluster.

Each job writes its own folder ``out_dir/<key>/``: ``outputs.parquet`` and ``manifest.json``
(``save_run``) and ``rows.json`` (the evaluate rows). The sweep then writes
``results.parquet`` / ``results.csv`` (the rows of every job, jobs in the order given, which
for ``plan`` is a fixed sorted order) and ``sweep.json`` (jobs and statuses). Nothing written
depends on which process ran a job or when it finished, so a serial and a Dask sweep give
byte-identical files, and a resumed sweep gives the same table as an uninterrupted one.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import logging
import statistics
import tempfile
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from . import __version__
from .atomic import write_atomic
from .plugins import as_given
from .run import Run, RunConfig, sha256_file, size_bytes

ROWS = "rows.json"
# job columns lead the combined table; the evaluate rows' columns follow, in first-seen order
JOB_COLUMNS = ("job", "log", "pipeline", "params", "seed", "rate_hz", "status", "error")
SWEEP_FILES = ("results.parquet", "results.csv", "sweep.json")
Evaluate = Callable[[Run], "list[dict] | dict"]


def _input_digest(path: str) -> str:
    """sha256 of a log file (or bag directory); a missing one still gets a key, and fails when run."""
    try:
        return sha256_file(path)
    except OSError:
        return f"unreadable:{path}"


@dataclass(frozen=True)
class Job:
    """One unit of work: replay ``log`` through ``pipeline`` (with ``params``) at ``rate_hz``.

    ``params`` may be given as a mapping; it is kept as sorted ``(name, value)`` pairs so that
    a Job is hashable. ``vectorised=False`` takes the engine's step-by-step path (same outputs).
    ``mode="closed"`` re-simulates the log's participant and trial in its scenario's world
    against the pipeline instead, stepped at ``rate_hz`` (the scenario's ``rate_hz`` is its own).
    """

    log: str
    pipeline: str
    seed: int = 0
    rate_hz: float = 100.0
    params: tuple = ()
    vectorised: bool = True
    mode: str = "open"
    #: plugin modules (dotted names or absolute ``.py`` paths) a worker imports before the job;
    #: a spec-named pipeline is resolved again there from ``pipeline`` (file paths made absolute)
    plugins: tuple[str, ...] = ()
    #: the mapping TOML the log is read through ('' for none)
    mapping: str = ""
    #: closed loop: the scenario (name or spec) to re-simulate instead of the one the log names
    scenario: str = ""
    #: hand-over (closed loop only): replay the log for ``from_s`` seconds, then continue it in closed
    #: loop (``replay.handover``); None: re-simulate the log's synthetic participant from the start
    from_s: float | None = None
    #: hand-over: the partner file (``replay fit-partner``) whose fitted person continues the log;
    #: given alone, the hand-over is at 0 s
    partner: str = ""

    def __post_init__(self) -> None:
        from .plugins import resolve

        if self.mode not in ("open", "closed"):
            raise ValueError(f"a job's mode is 'open' or 'closed', not {self.mode!r}")
        object.__setattr__(self, "log", str(self.log))
        object.__setattr__(self, "pipeline", resolve(self.pipeline))
        object.__setattr__(self, "params", tuple(sorted(dict(self.params).items())))
        object.__setattr__(self, "plugins", tuple(self.plugins))
        object.__setattr__(self, "mapping", str(self.mapping or ""))
        object.__setattr__(self, "scenario", resolve(self.scenario) if self.scenario else "")
        object.__setattr__(self, "partner", str(self.partner or ""))
        if self.partner and self.from_s is None:
            object.__setattr__(self, "from_s", 0.0)
        if self.from_s is not None:
            if self.mode != "closed":
                raise ValueError("a hand-over (--from, --partner) goes with the closed loop")
            object.__setattr__(self, "from_s", float(self.from_s))

    @property
    def hand_over(self) -> bool:
        """Whether the job replays its log and then hands over (``from_s`` or ``partner`` given)."""
        return self.from_s is not None

    def inputs(self) -> list[str]:
        """The files the job reads: its log, and its mapping and partner file where given."""
        return [
            self.log,
            *([self.mapping] if self.mapping else []),
            *([self.partner] if self.partner else []),
        ]

    def sources(self) -> list[dict]:
        """Provenance of the plugins this job runs: each spec with its source file's sha256 and
        distribution (paths left out, so the same sources give the same record anywhere)."""
        from .plugins import entry_point_target, is_spec, provenance

        specs = [*self.plugins, *(s for s in (self.pipeline, self.scenario) if is_spec(s))]
        out = [provenance(s, as_given(s)) for s in specs]
        for kind, name in (("pipelines", self.pipeline), ("scenarios", self.scenario)):
            # a plugin named by its entry point: its source and distribution, as for a spec
            target = entry_point_target(kind, name) if name and not is_spec(name) else None
            if target and not target.startswith("replay."):  # ours: the package version says it
                out.append({**provenance(target), "entry_point": name})
        return out

    def key(self, input_sha256: str | None = None, salt: str = "") -> str:
        """Stable id from the input's bytes (not its path), the configuration, the plugins' source
        hashes and the package version; names the job's folder, so a changed input, controller source
        or version never reuses old output. ``salt`` tells evaluations apart (which metrics)."""
        spec = {
            "input": input_sha256 or _input_digest(self.log),
            "pipeline": as_given(self.pipeline),
            "params": [list(p) for p in self.params],
            "seed": self.seed,
            "rate_hz": float(self.rate_hz),
            "vectorised": self.vectorised,
            "mode": self.mode,
            "version": __version__,
        }
        sources = self.sources()
        if sources:  # only then: the keys of jobs without plugins stay as they were
            spec["sources"] = sources
        if salt:
            spec["evaluate"] = salt
        if self.mapping:
            spec["mapping"] = _input_digest(self.mapping)
        if self.scenario:
            spec["scenario"] = as_given(self.scenario)
        if self.hand_over:
            spec["from_s"] = self.from_s
            spec["partner"] = _input_digest(self.partner) if self.partner else ""
        text = json.dumps(spec, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class JobResult:
    """What a job gave: its rows (from ``evaluate``), or the one-line error that stopped it."""

    key: str
    job: Job
    status: str  # "ok", "skipped" (done before; rows re-read) or "error"
    error: str = ""
    out_dir: str = ""
    rows: list[dict] = field(default_factory=list)
    #: where the error was raised in a plugin's own code: that plugin and its frames, else ""
    plugin_traceback: str = ""


@dataclass(frozen=True)
class SweepResult:
    """Every job's result, in job order, and the combined table as written."""

    results: list[JobResult]  # in job order
    table: pd.DataFrame
    out_dir: Path
    timings: dict[str, float]  # startup_s / close_s (Dask cluster or client), total_s

    def statuses(self) -> list[str]:
        return [r.status for r in self.results]


def plan(
    logs: Sequence[str | Path],
    pipelines: Sequence[str],
    seeds: Sequence[int],
    rate_hz: float | Mapping[str, float] = 100.0,
    vectorised: bool = True,
    mode: str = "open",
    params: Mapping[str, Mapping[str, Any]] | None = None,
    plugins: Sequence[str] = (),
    mapping: str | Path | None = None,
    scenario: str = "",
    from_s: float | None = None,
    partner: str | Path = "",
) -> list[Job]:
    """Every (log, pipeline, seed) combination, sorted by log path, pipeline name, seed;
    ``params[pipeline]`` are that pipeline's parameters (a trained model's path, say);
    ``rate_hz`` is one rate or one per log (by path as given); ``plugins`` are the modules every
    job's worker loads first; ``mapping`` the TOML every log is read through; ``from_s`` and
    ``partner`` make every closed-loop job a hand-over (see :class:`Job`)."""
    params = params or {}
    rates = {str(k): v for k, v in rate_hz.items()} if isinstance(rate_hz, Mapping) else {}
    return [
        Job(
            log,
            name,
            int(seed),
            float(rates[log]) if rates else float(rate_hz),  # type: ignore[arg-type]
            tuple(params.get(name, {}).items()),
            vectorised,
            mode,
            tuple(plugins),
            str(mapping or ""),
            scenario,
            from_s,
            str(partner or ""),
        )
        for log in sorted({str(p) for p in logs})
        for name in sorted(set(pipelines))
        for seed in sorted(set(seeds))
    ]


def default_evaluate(run: Run) -> list[dict]:
    """One row per run: who and what, and how many ticks (``run_comparison`` passes the metrics)."""
    return [
        {
            "log_id": run.log_id,
            "pipeline": run.config.pipeline,
            "mode": run.config.mode,
            "seed": run.config.seed,
            "ticks": len(run.outputs["intent/goal"]) if "intent/goal" in run.outputs else 0,
        }
    ]


def _plain(rows: list[dict] | dict) -> list[dict]:
    """Rows as JSON data: numpy scalars become Python ones, so that fresh rows and rows re-read
    from ``rows.json`` on resume are the same values (NaN is kept, as Python's json allows)."""

    def conv(v: Any) -> Any:
        if isinstance(v, np.generic | np.ndarray):
            return v.tolist()
        raise TypeError(f"an evaluate row holds a {type(v).__name__}, which is not JSON data")

    rows = [rows] if isinstance(rows, Mapping) else list(rows)
    return json.loads(json.dumps([dict(r) for r in rows], default=conv))


def _one_line(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {' '.join(str(exc).split())}"


def replay_job(job: Job) -> Run:
    """Replay one job: its plugins loaded, its log prepared (``prepare_log``: mapping, a recorded
    station adopted, the tick rate, where ``rate_hz`` is 0 the scenario's), open or closed loop."""
    from .engine import run_closed_loop, run_open_loop
    from .pipelines import make_pipeline
    from .plugins import load_plugins
    from .prepare import prepare_log

    load_plugins(job.plugins, env=False)
    pipeline = make_pipeline(job.pipeline, **dict(job.params))
    prepared = prepare_log(job.log, job.mapping or None, job.rate_hz or None)
    log = prepared.log
    if job.mode == "open":
        return run_open_loop(log, pipeline, prepared.rate_hz, job.seed, vectorised=job.vectorised)
    if job.hand_over:
        return _hand_over_job(job, log, pipeline)
    from .scenarios import closed_loop_for

    meta = dict(log.metadata)
    # the scenario may draw a trial's randomness per condition (independent trials per condition):
    # it is told which pipeline it meets, without the run's recorded metadata changing
    setup = {**meta, "closed_loop_pipeline": job.pipeline}
    scen, world, human, task = closed_loop_for(setup, job.seed, job.scenario)
    return run_closed_loop(
        world,
        human,
        pipeline,
        task,
        rate_hz=job.rate_hz or scen.rate_hz,
        seed=job.seed,
        max_s=scen.max_s,
        metadata=meta,
    )


def _hand_over_job(job: Job, log: Any, pipeline: Any) -> Run:
    """A hand-over job: the log replayed for ``job.from_s`` seconds, then continued by its
    scenario's world and the fitted (or the scenario's own) person against the pipeline."""
    from .handover import run_hand_over
    from .partner_fit import partner_for
    from .run import sha256_file
    from .scenarios import get_scenario, scenarios

    name = job.scenario or str(log.metadata.get("scenario", ""))
    scen = get_scenario(name) if job.scenario else scenarios().get(name)
    setup = scen.hand_over_setup() if scen is not None else None
    if scen is None or setup is None:
        offered = ", ".join(k for k, v in scenarios().items() if v.hand_over is not None)
        raise ValueError(
            f"a hand-over needs a log of a scenario that can rebuild its world from a log ({offered}), "
            f"not {name or 'a log without a scenario'!r}"
        )
    partner = partner_for(job.partner, dict(log.metadata), scen.name) if job.partner else None
    return run_hand_over(
        log,
        pipeline,
        setup,
        float(job.from_s or 0.0),
        rate_hz=job.rate_hz or scen.rate_hz,
        seed=job.seed,
        max_s=scen.max_s,
        partner=partner,
        partner_sha256=sha256_file(job.partner) if job.partner else "",
    )


def save_job(run: Run, job: Job, folder: str | Path) -> Path:
    """``save_run`` of a job's run: its log, mapping and partner file as inputs (with their sha256),
    its plugins' provenance, and where it handed over."""
    from .run import save_run

    sources = job.sources()
    extra = {**({"plugins": sources} if sources else {}), **({"mapping": job.mapping} if job.mapping else {})}
    if job.hand_over:
        extra["hand_over"] = {"from_s": job.from_s, "partner": Path(job.partner).name if job.partner else ""}
    return save_run(run, folder, inputs=job.inputs(), extra=extra or None)


def run_job(
    job: Job, out_dir: str | Path, evaluate: Evaluate | None = None, salt: str | None = None
) -> JobResult:
    """Run one job into ``out_dir/<key>/``. Never raises: a failure is an ``error`` result."""
    key = job.key(salt=_evaluate_tag(evaluate) if salt is None else salt)
    folder = Path(out_dir) / key
    try:
        run = replay_job(job)
        save_job(run, job, folder)
        rows = _plain((evaluate or default_evaluate)(run))
        # written last: with the manifest it marks the job as done for resume
        write_atomic(folder / ROWS, json.dumps(rows, indent=1) + "\n")
        return JobResult(key, job, "ok", "", str(folder), rows)
    except Exception as exc:  # any failure of one job is that job's result, not the sweep's
        return JobResult(key, job, "error", _one_line(exc), str(folder), [], _plugin_traceback(exc))


def _plugin_traceback(exc: BaseException) -> str:
    """The plugin's own frames where ``exc`` came from a plugin's code (a bug to show), else ''."""
    from .plugins import PluginFailure, blame, format_user_traceback

    if isinstance(exc, PluginFailure) and exc.__cause__ is not None:
        return f"{exc}\n{format_user_traceback(exc.__cause__)}"
    found = blame(exc)
    if found is None:
        return ""
    return f"plugin {found[0]!r} raised {_one_line(exc)}\n{format_user_traceback(exc)}"


def _finished(job: Job, key: str, folder: Path, input_sha: str) -> JobResult | None:
    """The saved result of ``job`` if its folder holds a complete, matching run, else None."""
    from .pipelines import make_pipeline

    try:
        manifest = json.loads((folder / "manifest.json").read_text())
        pipe = make_pipeline(job.pipeline, **dict(job.params))
        params = dict(pipe.params)  # defaults filled in
        config = dataclasses.asdict(RunConfig(pipe.name, job.seed, job.rate_hz, job.mode, params))
        expected = json.loads(json.dumps(config, default=str))  # as the manifest holds it
        matches = (
            manifest["inputs"]
            == {
                Path(job.log).name: input_sha,
                **{Path(p).name: _input_digest(p) for p in job.inputs()[1:]},
            }
            and manifest["config"] == expected
            and manifest["version"] == __version__
            and manifest["outputs"]["outputs.parquet"] == sha256_file(folder / "outputs.parquet")
        )
        if not matches:
            return None
        rows = json.loads((folder / ROWS).read_text())
    except (OSError, ValueError, KeyError, TypeError):  # missing or half-written: run it again
        return None
    except Exception:  # a plugin's factory failed: the job runs again and reports it
        return None
    return JobResult(key, job, "skipped", "", str(folder), rows)


def local_cluster(workers: int = 2) -> Any:
    """A ``distributed.LocalCluster`` of ``workers`` single-thread processes on loopback, quiet."""
    from distributed import LocalCluster

    return LocalCluster(
        n_workers=workers,
        threads_per_worker=1,  # the jobs are CPU-bound Python: one process per core
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
        # without a dashboard the scheduler still serves /health etc., by default on port 8787;
        # any free loopback port spares a "port in use" warning when two clusters run at once
        scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
        silence_logs=logging.ERROR,
        # the workers' statistical profiler samples each task every 10 ms: a few per cent of a
        # CPU-bound job, for a profile nobody reads here (passed to each worker by its nanny)
        config={"distributed.worker.profile.enabled": False},
    )


@contextlib.contextmanager
def _client(scheduler: str | None, workers: int) -> Iterator[Any]:
    from distributed import Client

    if scheduler:
        with Client(scheduler) as client:
            yield client
        return
    with local_cluster(workers) as cluster, Client(cluster) as client:
        yield client


def _size(path: str) -> int:
    """A log's size for ordering the jobs (0 for a missing one: its job fails when run)."""
    try:
        return size_bytes(path)
    except OSError:
        return 0


def _run_dask(
    todo: dict[str, Job], out_dir: Path, evaluate, workers, scheduler, timings
) -> Iterator[tuple[str, JobResult]]:
    from distributed import as_completed

    t0 = time.perf_counter()
    with _client(scheduler, workers) as client:
        timings["startup_s"] = time.perf_counter() - t0
        # longest first (a longer log is a longer job): no long job is left to run alone at the end;
        # results are still written in plan order, so the files do not depend on this
        items = sorted(todo.items(), key=lambda kv: -_size(kv[1].log))
        # explicit keys from Job.key: deterministic task names; pure=False so nothing is cached by value
        futures = client.map(
            run_job,
            [job for _, job in items],
            key=[f"replay-job-{k}" for k, _ in items],
            pure=False,
            out_dir=out_dir,
            evaluate=evaluate,
        )
        by_future = dict(zip(futures, items, strict=True))
        for fut in as_completed(futures):
            key, job = by_future[fut]
            try:
                yield key, fut.result()
            except Exception as exc:  # the worker died or the result could not be sent back
                yield key, JobResult(key, job, "error", _one_line(exc), str(out_dir / key), [])
        t0 = time.perf_counter()
    timings["close_s"] = time.perf_counter() - t0


def _evaluate_tag(evaluate: Evaluate | None) -> str:
    """What tells one evaluation from another in a job's key: '' for the default, a frozen
    dataclass's ``tag()`` where it has one (which metrics, and the source of a metric a spec names),
    else its repr (its fields), else the function's qualified name."""
    if evaluate is None or evaluate is default_evaluate:
        return ""
    if dataclasses.is_dataclass(evaluate):
        tag = getattr(evaluate, "tag", None)
        return str(tag()) if callable(tag) else repr(evaluate)
    return (
        f"{getattr(evaluate, '__module__', '')}.{getattr(evaluate, '__qualname__', type(evaluate).__name__)}"
    )


def run_sweep(
    jobs: Sequence[Job],
    out_dir: str | Path,
    executor: str = "serial",
    workers: int = 2,
    scheduler: str | None = None,
    resume: bool = True,
    progress: bool = True,
    evaluate: Evaluate | None = None,
) -> SweepResult:
    """Run ``jobs`` (``executor`` "serial" or "dask") and write the combined table and ``sweep.json``.

    With "dask", ``scheduler`` is the address of a running scheduler; without it a local
    cluster of ``workers`` processes is started and closed. ``evaluate`` must then be
    picklable, and log paths valid on the workers. With ``resume``, jobs whose folder holds a
    matching finished run are skipped and their saved rows reused.
    """
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    if executor not in ("serial", "dask"):
        raise ValueError(f"executor must be 'serial' or 'dask', not {executor!r}")
    t_start = time.perf_counter()
    out = Path(out_dir).resolve()  # workers may not share our working directory
    out.mkdir(parents=True, exist_ok=True)
    digests = {log: _input_digest(log) for log in sorted({j.log for j in jobs})}  # hash each file once
    salt = _evaluate_tag(evaluate)
    keys = [j.key(digests[j.log], salt) for j in jobs]
    done: dict[str, JobResult] = {}
    todo: dict[str, Job] = {}  # by key: identical jobs (same bytes, config) run once
    for key, job in zip(keys, jobs, strict=True):
        if key in done or key in todo:
            continue
        found = _finished(job, key, out / key, digests[job.log]) if resume else None
        if found is not None:
            done[key] = found
        else:
            todo[key] = job
    timings = {"startup_s": 0.0, "close_s": 0.0}
    columns = [TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn()]
    with Progress(*columns, console=Console(stderr=True), disable=not progress) as bar:
        task = bar.add_task(f"{executor} sweep", total=len(done) + len(todo), completed=len(done))
        if executor == "serial" or not todo:  # nothing to run: no cluster to start
            stream = ((key, run_job(job, out, evaluate, salt)) for key, job in todo.items())
        else:
            stream = _run_dask(todo, out, evaluate, workers, scheduler, timings)
        # by the planned key: a log rewritten while the sweep runs gives its result another key
        for key, res in stream:
            done[key] = res
            bar.advance(task)
    results = [dataclasses.replace(done[k], job=j) for k, j in zip(keys, jobs, strict=True)]
    table = _write_outputs(results, out)
    timings["total_s"] = time.perf_counter() - t_start
    return SweepResult(results, table, out, timings)


def _write_outputs(results: list[JobResult], out: Path) -> pd.DataFrame:
    """``results.parquet``, ``results.csv`` and ``sweep.json``: functions of the results' content
    and order only (no timestamps, hosts or worker names), so the same sweep gives the same bytes."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    records, extra = [], {}
    for r in results:
        base = {
            "job": r.key,
            "log": r.job.log,
            "pipeline": as_given(r.job.pipeline),
            "params": json.dumps(dict(r.job.params), sort_keys=True, default=str),
            "seed": r.job.seed,
            "rate_hz": float(r.job.rate_hz),
            "status": "error" if r.status == "error" else "ok",  # a resumed job is as good as a fresh one
            "error": r.error or None,
        }
        for row in r.rows or [{}]:
            extra.update(dict.fromkeys(k for k in row if k not in base))
            records.append({**base, **{k: v for k, v in row.items() if k not in base}})
    table = pd.DataFrame.from_records(records, columns=[*JOB_COLUMNS, *extra])
    buf = pa.BufferOutputStream()
    pq.write_table(pa.Table.from_pandas(table, preserve_index=False), buf)
    write_atomic(out / "results.parquet", buf.getvalue().to_pybytes())
    write_atomic(out / "results.csv", table.to_csv(index=False, lineterminator="\n"))
    sweep = {
        "package": "hrc-replay",
        "version": __version__,
        "jobs": [{**_job_record(r.job), "key": r.key, "status": r.status, "error": r.error} for r in results],
    }
    write_atomic(out / "sweep.json", json.dumps(sweep, indent=2, sort_keys=True, default=str) + "\n")
    return table


def _job_record(job: Job) -> dict:
    """A job as ``sweep.json`` holds it: plugin files by name and source hash, never by path."""
    rec = dataclasses.asdict(job)
    rec["pipeline"] = as_given(job.pipeline)
    rec["plugins"] = [as_given(p) for p in job.plugins]
    rec["scenario"] = as_given(job.scenario)
    rec["mapping"] = Path(job.mapping).name if job.mapping else ""
    for name in ("scenario", "mapping"):
        if not rec[name]:
            del rec[name]
    rec["sources"] = job.sources()
    if not rec["plugins"]:
        del rec["plugins"]
    if not rec["sources"]:
        del rec["sources"]
    return rec


def _steal() -> tuple[int, int]:
    """(stolen, total) CPU ticks so far, from /proc/stat on Linux; (0, 0) elsewhere."""
    try:
        ticks = [int(v) for v in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:9]]
    except (OSError, ValueError):
        return 0, 0
    return ticks[7], sum(ticks)


def bench_jobs(folder: Path, n_jobs: int, rate_hz: float) -> list[Job]:
    """The sweep benchmarks' jobs: synthetic reaching trials (two per participant) written into
    ``folder`` × ``nearest-goal`` / ``complementary-goal``, on the step-by-step path."""
    from .readers.writers import write_mcap
    from .scenarios import get_scenario

    synthesize = get_scenario("reaching").synthesize  # the baselines' task: our quickest trials
    folder.mkdir(parents=True, exist_ok=True)
    logs = []
    for participant in range(1, -(-n_jobs // 4) + 1):  # two trials each, two pipelines per log
        for trial in (1, 2):
            logs.append(folder / f"reaching-p{participant:02d}-t{trial}.mcap")
            write_mcap(synthesize(participant, trial, seed=0), logs[-1])
    return plan(logs, ("nearest-goal", "complementary-goal"), [0], rate_hz, vectorised=False)[:n_jobs]


def bench_sweep(
    n_jobs: int = 40,
    workers: int = 2,
    workdir: str | Path | None = None,
    repeats: int = 3,
    rate_hz: float = 2000.0,
) -> dict[str, Any]:
    """Serial against a ``workers``-process local Dask cluster on the same ``n_jobs`` jobs.

    Jobs are synthetic reaching trials (two per participant) × ``nearest-goal`` /
    ``complementary-goal`` on the engine's step-by-step path (about 0.4 s each at 2 kHz).
    Serial runs, sweeps on a running cluster (started and warmed once, as a lab's cluster
    would be, and passed as ``scheduler``) and a warm process pool alternate ``repeats``
    times; medians are reported. ``speedup`` is serial over the running cluster;
    ``cold_speedup`` is one sweep that starts and closes its own cluster (``cold_s``).
    ``pool_speedup`` (a ``ProcessPoolExecutor`` started beforehand) is what plain processes
    gain on this machine right now; ``steal`` is the share of CPU time the hypervisor gave to
    other virtual machines meanwhile.
    """
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    spawn = multiprocessing.get_context("spawn")  # as Dask's workers: no fork of a threaded process
    with (
        tempfile.TemporaryDirectory(prefix="replay-bench-") as tmp,
        ProcessPoolExecutor(workers, mp_context=spawn) as pool,
        local_cluster(workers) as cluster,
    ):
        root = Path(workdir) if workdir is not None else Path(tmp)
        jobs = bench_jobs(root / "logs", n_jobs, rate_hz)
        warm = jobs[: 2 * workers]
        list(pool.map(run_job, warm, [root / "warm"] * len(warm)))  # start, import
        run_sweep(
            warm, root / "warm-dask", "dask", workers, cluster.scheduler_address, resume=False, progress=False
        )
        names = ("serial", "dask", "pool")
        runs: dict[str, list[float]] = {k: [] for k in names}
        steal = {k: [0, 0] for k in names}
        outputs = set()

        def sweep(executor: str, out: Path, scheduler: str | None) -> list[str]:
            res = run_sweep(jobs, out, executor, workers, scheduler, resume=False, progress=False)
            outputs.add(tuple((out / n).read_bytes() for n in SWEEP_FILES))
            return res.statuses()

        for i in range(repeats):
            for executor in names:
                out = root / f"{executor}-{i}"
                t0, s0 = time.perf_counter(), _steal()
                if executor == "pool":
                    statuses = [r.status for r in pool.map(run_job, jobs, [out] * len(jobs))]
                else:
                    statuses = sweep(executor, out, cluster.scheduler_address if executor == "dask" else None)
                runs[executor].append(time.perf_counter() - t0)
                steal[executor] = [a + b - c for a, b, c in zip(steal[executor], _steal(), s0, strict=True)]
                if any(s != "ok" for s in statuses):
                    raise RuntimeError(f"{executor}: bench jobs failed: {statuses}")
        t0 = time.perf_counter()
        cold = run_sweep(jobs, root / "cold", "dask", workers, None, resume=False, progress=False)
        cold_s = time.perf_counter() - t0
        outputs.add(tuple((root / "cold" / n).read_bytes() for n in SWEEP_FILES))
    median = {k: statistics.median(v) for k, v in runs.items()}
    return {
        "jobs": len(jobs),
        "workers": workers,
        "serial_s": round(median["serial"], 3),
        "dask_s": round(median["dask"], 3),
        "speedup": round(median["serial"] / median["dask"], 3),
        "cold_s": round(cold_s, 3),
        "cold_startup_s": round(cold.timings["startup_s"], 3),
        "cold_speedup": round(median["serial"] / cold_s, 3),
        "identical": len(outputs) == 1,
        "pool_s": round(median["pool"], 3),
        "pool_speedup": round(median["serial"] / median["pool"], 3),
        "steal": {k: round(a / b, 3) if b else None for k, (a, b) in steal.items()},
        "runs_s": {k: [round(t, 3) for t in v] for k, v in runs.items()},
    }


__all__ = ["Job", "JobResult", "SweepResult", "bench_sweep", "local_cluster", "plan", "run_job", "run_sweep"]
