"""``replay bench``'s co-manipulation section: open-loop and closed-loop speed against real time.

1. Open loop: a 60 s log (testing trials end to end: 1 kHz wrenches, 125 Hz pose) replayed at
   125 Hz through ``comanip-ml`` (features, Random Forest, voting, controller) on its vectorised
   path; log seconds per wall second, median of ``repeats`` (target: at least 500).
2. Closed loop: the preset's test phase in small, ``participants`` × 10 testing trials × the four
   modes, run as the preset runs it (a closed-loop sweep: re-simulation, saving, metrics), serially
   and on ``workers`` Dask workers; simulated seconds per wall second in aggregate (target: 100).

The model is a Random Forest of the study's larger size (50 trees, depth 10) trained on two
participants' training trials first.
"""

from __future__ import annotations

import dataclasses
import statistics
import sys
import time
from pathlib import Path
from typing import Any

from replay.bench import BenchSection
from replay.log import Log, concat_streams

MODES = ("comanip-ml", "comanip-rb", "comanip-passive", "comanip-unyielding")


def train_model(folder: Path) -> dict[str, dict[str, Any]]:
    """A 50-tree, depth-10 forest and fitted rules from two participants' training trials."""
    from sklearn.ensemble import RandomForestClassifier

    from replay.features import FEATURE_NAMES, PATTERNS, feature_table
    from replay.learn.model_io import save_model
    from replay.learn.rules import RuleClassifier

    from .scenario import synthesize

    logs = [synthesize(p, t, seed=0) for p in (1, 2) for t in range(1, 17)]
    import pandas as pd

    table = pd.concat([feature_table(log) for log in logs], ignore_index=True)
    table = table[table.label != ""]
    X, y = table[list(FEATURE_NAMES)].to_numpy(), table.label.map(PATTERNS.index).to_numpy()
    rf = RandomForestClassifier(n_estimators=50, max_depth=10, random_state=0).fit(X, y)
    rules = RuleClassifier().fit(X, y)
    folder.mkdir(parents=True, exist_ok=True)
    return {
        "comanip-ml": {"model": str(save_model(folder / "rf.skops", rf, FEATURE_NAMES))},
        "comanip-rb": {"rules": str(rules.save_json(folder / "rules.json"))},
    }


def long_log(seconds: float = 60.0) -> Log:
    """Testing trials end to end (each shifted to start where the previous ended), cut at ``seconds``."""
    from .scenario import synthesize

    names = ("human/wrench", "robot/wrench", "object/pose", "object/twist", "truth/pattern")
    parts, t0, offset, trial, meta = [], None, 0, 1, {}
    while offset < seconds * 1e9:
        log = synthesize(1 + trial // 5, 1 + trial % 5, seed=0, condition="test:comanip-unyielding")
        t0 = log.start_ns if t0 is None else t0
        shift = offset - (log.start_ns - t0)
        parts.append({n: dataclasses.replace(log[n], t_ns=log[n].t_ns + shift) for n in names})
        offset += log.end_ns - log.start_ns + 8_000_000
        trial += 1
        meta = log.metadata
    streams = [concat_streams([p[n] for p in parts]).between(t0, t0 + int(seconds * 1e9)) for n in names]
    return Log.from_streams(streams, metadata={**meta, "log_id": "comanip-60s"})


def comanipulation_benchmark(
    work: Path, repeats: int = 3, participants: int = 2, workers: int = 2, progress: bool = True
) -> dict[str, Any]:
    from replay.batch import plan, run_sweep
    from replay.engine import run_open_loop
    from replay.pipelines import make_pipeline
    from replay.report.compare import Evaluator
    from replay.study_run import write_trials

    say = (lambda m: print(m, file=sys.stderr)) if progress else (lambda m: None)
    say("  training a forest (50 trees, depth 10) and rules")
    params = train_model(work / "models")
    params["comanip-ml"]["vote"] = params["comanip-rb"]["vote"] = 10
    log = long_log(60.0)
    span = (log.end_ns - log.start_ns) / 1e9
    rates = []
    for i in range(repeats):
        say(f"  open loop {i + 1}/{repeats}")
        pipe = make_pipeline("comanip-ml", **params["comanip-ml"])
        t0 = time.perf_counter()
        run_open_loop(log, pipe, 125.0)
        rates.append(span / (time.perf_counter() - t0))
    paths = write_trials("comanipulation", participants, 10, work / "logs", "plan")
    jobs = plan([str(p) for p in paths], MODES, [0], 125.0, mode="closed", params=params)
    walls: dict[str, float] = {}
    simulated = 0.0
    for executor in ("serial", "dask"):
        say(f"  closed loop, {len(jobs)} runs, {executor}")
        t0 = time.perf_counter()
        res = run_sweep(
            jobs, work / executor, executor, workers, resume=False, progress=False, evaluate=Evaluator()
        )
        walls[executor] = time.perf_counter() - t0
        if any(s != "ok" for s in res.statuses()):
            raise RuntimeError(
                f"co-manipulation bench runs failed: {[r.error for r in res.results if r.error]}"
            )
        simulated = sum(
            r["value"] for r in res.table.to_dict("records") if r.get("metric") == "task_completion_time"
        )
    return {
        "open_loop_log_s": round(span, 3),
        "open_loop_pipeline": "comanip-ml (50 trees, depth 10, vote 10)",
        "open_loop_x_realtime": round(statistics.median(rates), 1),
        "closed_loop_runs": len(jobs),
        "closed_loop_simulated_s": round(simulated, 1),
        "closed_loop_serial_s": round(walls["serial"], 2),
        "closed_loop_dask_s": round(walls["dask"], 2),
        "closed_loop_workers": workers,
        "closed_loop_x_realtime_serial": round(simulated / walls["serial"], 1),
        "closed_loop_x_realtime_dask": round(simulated / walls["dask"], 1),
    }


def summary_lines(c: dict[str, Any]) -> list[str]:
    return [
        f"co-manipulation ({c['open_loop_pipeline']}):",
        f"  open loop, {c['open_loop_log_s']} s log at 125 Hz: x{c['open_loop_x_realtime']} real time",
        f"  closed-loop test phase, {c['closed_loop_runs']} runs "
        f"({c['closed_loop_simulated_s']} s simulated): "
        f"x{c['closed_loop_x_realtime_serial']} serial, x{c['closed_loop_x_realtime_dask']} on "
        f"{c['closed_loop_workers']} Dask workers (cluster start included)",
    ]


def _section(work: Path, progress: bool) -> dict[str, Any]:
    return comanipulation_benchmark(work, progress=progress)


#: the study's section of ``replay bench`` (entry point ``hrc_replay.bench``)
SECTION = BenchSection("comanipulation", "co-manipulation benchmark", _section, summary_lines)
