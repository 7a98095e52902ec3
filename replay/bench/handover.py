"""The hand-over bench: fitting a scenario's person, and handing recordings over to the closed loop.

For every scenario that fits its person (``Scenario.fit_partner``), rebuilds its world from a log
(``Scenario.hand_over``) and names the controller of its synthesised logs
(``Scenario.recorded_pipeline``, for each log): a few participants' trials are synthesised and
written as MCAP, then timed (medians of the repeats, wall clock, in this process):

- ``fit_ms_per_log``: ``replay.partner_fit.fit_partner`` on every log, reading included, per log;
- ``handover_x_realtime``: every log replayed to half its length and handed over to the closed loop
  with its fitted person, simulated seconds (the log's start to the run's end) over wall seconds;
- ``fidelity``: the median replay-fidelity figures of the logs re-simulated from 0 s with their
  fitted person (``replay.fidelity``), so that speed and faithfulness are read side by side.
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path
from typing import Any


def _scenarios(only: tuple[str, ...] = ()) -> dict[str, Any]:
    from ..scenarios import scenarios

    return {
        name: s
        for name, s in sorted(scenarios().items())
        if s.fit_partner is not None
        and s.hand_over is not None
        and s.recorded_pipeline
        and (not only or name in only)
    }


def _time(fn: Any, repeats: int) -> tuple[float, Any]:
    """The median wall time (s) of ``repeats`` calls, and the last call's result."""
    times, out = [], None
    for _ in range(max(repeats, 1)):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def scenario_handover_benchmark(
    name: str, work: Path, participants: int = 2, trials: int = 3, repeats: int = 3
) -> dict[str, Any]:
    """One scenario's fit time per log, hand-over speed against real time, and replay fidelity."""
    from ..atomic import write_text_atomic
    from ..batch import Job, replay_job
    from ..fidelity import fidelity_summary, replay_fidelity
    from ..partner_fit import fit_partner, to_toml
    from ..readers import open_log
    from ..readers.writers import write_mcap
    from ..scenarios import get_scenario, synthesize_logs

    scen = get_scenario(name)
    folder = work / name
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for log in synthesize_logs(name, participants, trials, seed=11):
        path = folder / f"{log.metadata['log_id']}.mcap"
        write_mcap(log, path)
        paths.append(path)
    fit_s, fit = _time(lambda: fit_partner(paths), repeats)
    partner = folder / "partner.toml"
    write_text_atomic(partner, to_toml(fit))

    drivers = {p: scen.recorded_pipeline_for(dict(open_log(p).metadata)) for p in paths}

    def hand_over_all() -> float:
        simulated = 0.0
        for path in paths:
            log = open_log(path)
            half = ((log.end_ns or 0) - (log.start_ns or 0)) / 2e9
            job = Job(str(path), drivers[path], 0, 0.0, mode="closed", from_s=half, partner=str(partner))
            run = replay_job(job)  # rate 0: the scenario's own
            simulated += ((run.world.end_ns or 0) - (log.start_ns or 0)) / 1e9
        return simulated

    wall_s, simulated_s = _time(hand_over_all, repeats)
    rows = [replay_fidelity(p, drivers[p], partner) for p in paths]
    summary = fidelity_summary(rows)[name]
    return {
        "logs": len(paths),
        "recorded_pipeline": ", ".join(sorted(set(drivers.values()))),
        "fit_ms_per_log": round(1000 * fit_s / len(paths), 2),
        "handover_simulated_s": round(simulated_s, 2),
        "handover_wall_s": round(wall_s, 3),
        "handover_x_realtime": round(simulated_s / wall_s, 1) if wall_s > 0 else float("nan"),
        "fidelity": {
            "stream_rms": {k: round(v, 5) for k, v in summary["stream_rms"].items()},
            "duration_abs_err_s": round(summary["duration_abs_err_s"], 3),
        },
    }


def handover_benchmark(work: Path, progress: bool = True, only: tuple[str, ...] = ()) -> dict[str, Any]:
    """Every scenario's hand-over figures (``scenario_handover_benchmark``), by scenario name."""
    import sys

    out = {}
    for name in _scenarios(only):
        if progress:
            print(f"  hand-over: {name}", file=sys.stderr)
        out[name] = scenario_handover_benchmark(name, work / "handover")
    return out


__all__ = ["handover_benchmark", "scenario_handover_benchmark"]
