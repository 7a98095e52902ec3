"""``replay bench``'s assembly section: the whole ``assembly`` preset against real time.

The preset as ``replay compare --preset assembly`` runs it: 15 participants' trial plans
synthesised and written, both algorithms re-simulated in closed loop (30 runs of the Kinova
world at 10 Hz), saved, their metrics computed, the statistics and the report (figures
included) written. Simulated seconds are the runs' ``task_completion_time``; the section
reports them per wall second for the whole preset and for its closed-loop sweep alone
(re-simulation, saving, metrics), median of ``repeats`` (target: at least 200 for the whole).
The first repeat is also reported alone: in a fresh process it pays the imports (matplotlib,
pingouin, statsmodels, scipy.signal: about 2.5 s here) that a ``replay compare`` command pays.
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path
from typing import Any

from replay.bench import BenchSection

TARGET_X = 200.0


def assembly_benchmark(
    work: Path, repeats: int = 3, participants: int | None = None, progress: bool = True
) -> dict[str, Any]:
    import pandas as pd

    from replay.study_run import run_study

    say = (lambda m: print(m, file=sys.stderr)) if progress else (lambda m: None)
    whole, sweep, simulated, runs, violations = [], [], 0.0, 0, 0.0
    for i in range(repeats):
        say(f"  assembly preset {i + 1}/{repeats}")
        out = work / f"assembly-{i}"
        t0 = time.perf_counter()
        # the preset itself: its sensitivity grid is a separate analysis, not part of the timing
        run_study("assembly", out, participants=participants, progress=False, sensitivity=False)
        whole.append(time.perf_counter() - t0)
        df = pd.read_parquet(out / "metrics.parquet")
        times = df[df.metric == "task_completion_time"]["value"]
        simulated, runs = float(times.sum()), int(len(times))
        violations = float(df[df.metric == "constraint_violations"]["value"].sum())
        sweep.append(_sweep_seconds(out))
    out: dict[str, Any] = {
        "runs": runs,
        "simulated_s": round(simulated, 1),
        "whole_s": round(statistics.median(whole), 2),
        "x_realtime": round(simulated / statistics.median(whole), 1),
        "first_s": round(whole[0], 2),
        "first_x_realtime": round(simulated / whole[0], 1),
        "target_x": TARGET_X,
        "repeats": repeats,
        "constraint_violations": violations,
    }
    if sweep:  # always, but kept optional for the summary
        out["sweep_s"] = round(statistics.median(sweep), 2)
        out["sweep_x_realtime"] = round(simulated / statistics.median(sweep), 1)
    return out


def _sweep_seconds(out: Path) -> float:
    """Wall seconds of the preset's closed-loop sweep alone, run again on the logs it wrote."""
    from replay.batch import plan, run_sweep
    from replay.report.compare import Evaluator
    from replay.study import get_study

    from .scenario import CONTROL_HZ

    logs = sorted(str(p) for p in (out / "logs").glob("*.mcap"))
    jobs = plan(logs, get_study("assembly").pipeline_names(), [0], CONTROL_HZ, mode="closed")
    t0 = time.perf_counter()
    res = run_sweep(jobs, out / "sweep-again", "serial", resume=False, progress=False, evaluate=Evaluator())
    wall = time.perf_counter() - t0
    if any(s != "ok" for s in res.statuses()):
        raise RuntimeError(f"assembly bench runs failed: {[r.error for r in res.results if r.error]}")
    return wall


def summary_lines(a: dict[str, Any]) -> list[str]:
    lines = [
        f"assembly preset ({a['runs']} closed-loop runs, {a['simulated_s']} s simulated, report included): "
        f"{a['whole_s']} s, x{a['x_realtime']} real time (target x{a['target_x']:.0f}; "
        f"median of {a.get('repeats', 1)}); "
        f"constraint violations {a['constraint_violations']:.0f}",
    ]
    if "first_s" in a and a.get("repeats", 1) > 1:
        lines.append(f"  its first run alone: {a['first_s']} s, x{a['first_x_realtime']}")
    if "sweep_x_realtime" in a:
        lines.append(f"  its closed-loop sweep (re-simulation, saving, metrics): x{a['sweep_x_realtime']}")
    return lines


def _section(work: Path, progress: bool) -> dict[str, Any]:
    return assembly_benchmark(work, progress=progress)


#: the study's section of ``replay bench`` (entry point ``hrc_replay.bench``)
SECTION = BenchSection("assembly", "assembly benchmark", _section, summary_lines)
