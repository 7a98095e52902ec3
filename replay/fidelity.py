"""Replay fidelity: how far a recording's re-simulation, with its own controller, strays from it.

A closed loop on recorded logs is only as good as its model of the person. ``replay_fidelity``
re-simulates a recording with the controller that drove its robot (``pipeline``) and the person
fitted to the participant (``partner``, a ``replay fit-partner`` file; or the scenario's own
simulated participant), handing over at ``from_s``, and compares the two:

- per stream the scenario names in ``Scenario.fidelity``: the RMS distance between the recorded
  and the re-simulated values of the leading columns (a position in m, a force in N), over the
  recorded samples from the hand-over to the end of the shorter of the two (the re-simulation
  interpolated linearly to each recorded stamp, so that its tick rate adds no lag of its own);
- the trial's duration, recorded and re-simulated (s);
- each metric that both give a finite value: the recording's (its own controller's decisions
  replayed open loop) and the re-simulation's.

``fidelity_summary`` gives the median of each figure across logs, per scenario.
"""

from __future__ import annotations

import statistics
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .log import Log


def stream_error(recorded: Log, simulated: Log, name: str, columns: int, from_ns: int) -> float:
    """RMS distance (the stream's unit) of the first ``columns`` values of stream ``name`` between
    the recording and the re-simulation (interpolated linearly to the recorded stamps), over recorded
    samples in [``from_ns``, the earlier end]; NaN where either lacks the stream or they do not overlap."""
    rec, sim = recorded.streams.get(name), simulated.streams.get(name)
    if rec is None or sim is None or not len(rec) or not len(sim):
        return float("nan")
    start, end = max(from_ns, int(sim.t_ns[0])), min(int(rec.t_ns[-1]), int(sim.t_ns[-1]))
    keep = (rec.t_ns >= start) & (rec.t_ns <= end)
    if not keep.any():
        return float("nan")
    # times relative to the first kept stamp: float64 keeps ns there, not at 1.7e18
    t0 = int(rec.t_ns[keep][0])
    at, st = (rec.t_ns[keep] - t0).astype(float), (sim.t_ns - t0).astype(float)
    sim_at = np.column_stack([np.interp(at, st, sim.values[:, k]) for k in range(columns)])
    diff = sim_at - rec.values[keep, :columns]
    return float(np.sqrt(np.mean(np.sum(diff**2, axis=1))))


def _duration(log: Log) -> float:
    return ((log.end_ns or 0) - (log.start_ns or 0)) / 1e9


def recorded_pipeline(path: str | Path, mapping: str | Path | None = None, scenario: str = "") -> str:
    """The controller that drove the robot of a log's scenario's synthesised trials
    (``Scenario.recorded_pipeline``); a ``ValueError`` where the scenario names none."""
    from .prepare import prepare_log
    from .scenarios import get_scenario, scenarios

    meta = dict(prepare_log(path, mapping).log.metadata)
    name = scenario or str(meta.get("scenario", ""))
    scen = get_scenario(name) if scenario else scenarios().get(name)
    found = scen.recorded_pipeline_for(meta) if scen is not None else ""
    if not found:
        raise ValueError(
            f"{path}: name the controller that drove the recorded robot with --pipeline "
            f"(scenario {name or '?'!r} names none)"
        )
    return found


def replay_fidelity(
    path: str | Path,
    pipeline: str = "",
    partner: str | Path | None = None,
    from_s: float = 0.0,
    rate_hz: float | None = None,
    seed: int = 0,
    metrics: Sequence[str] | None = None,
    mapping: str | Path | None = None,
    scenario: str = "",
) -> dict[str, Any]:
    """One recording's fidelity row: its ids, the hand-over, the per-stream errors, the durations
    and the metrics recorded against re-simulated; ``pipeline`` (default: the scenario's
    ``recorded_pipeline``) is the controller that drove the recorded robot; ``scenario`` (a name or
    spec) the world that continues it where the log's metadata does not name a registered one."""
    from .batch import Job, replay_job
    from .metrics.table import evaluate
    from .run import Run
    from .scenarios import get_scenario

    pipeline = pipeline or recorded_pipeline(path, mapping, scenario)
    closed = Job(
        str(path),
        pipeline,
        seed,
        rate_hz or 0.0,
        mode="closed",
        mapping=str(mapping or ""),
        scenario=scenario,
        from_s=from_s,
        partner=str(partner or ""),
    )
    resim = replay_job(closed)
    recorded = replay_job(Job(str(path), pipeline, seed, rate_hz or 0.0, mapping=str(mapping or "")))
    log = recorded.world
    scen = get_scenario(scenario or str(log.metadata.get("scenario", "")))
    start = log.start_ns or 0
    hand_ns = start + int(round(float(resim.outputs.metadata["hand_over_s"]) * 1e9))
    errors = {
        name: {
            "rms": stream_error(log, resim.world, name, k, hand_ns),
            "unit": (log[name].units[0] if name in log and log[name].units else ""),
        }
        for name, k in sorted(scen.fidelity.items())
    }
    rec_m = {r["metric"]: r for r in evaluate(recorded, metrics)}
    sim_m = {r["metric"]: r for r in evaluate(Run(resim.config, resim.outputs, resim.world), metrics)}
    compared = {
        name: {"recorded": float(r["value"]), "resimulated": float(sim_m[name]["value"]), "unit": r["unit"]}
        for name, r in sorted(rec_m.items())
        if name in sim_m and _finite(r["value"]) and _finite(sim_m[name]["value"])
    }
    return {
        "log": Path(path).name,
        "scenario": scen.name,
        "participant": str(log.metadata.get("participant", "")),
        "pipeline": resim.config.pipeline,
        "partner": Path(partner).name if partner else "",
        "hand_over_s": float(resim.outputs.metadata["hand_over_s"]),
        "errors": errors,
        "duration_s": {"recorded": _duration(log), "resimulated": _duration(resim.world)},
        "metrics": compared,
    }


def _finite(v: Any) -> bool:
    try:
        return bool(np.isfinite(float(v)))
    except (TypeError, ValueError):
        return False


def fidelity_summary(rows: Sequence[dict]) -> dict[str, dict[str, Any]]:
    """Per scenario, the median across logs of each stream's error, of the duration's absolute
    error (s) and of each metric's absolute difference, with the number of logs."""
    out: dict[str, dict[str, Any]] = {}
    for scen in sorted({r["scenario"] for r in rows}):
        mine = [r for r in rows if r["scenario"] == scen]
        streams: dict[str, list[float]] = {}
        for r in mine:
            for name, e in r["errors"].items():
                if np.isfinite(e["rms"]):
                    streams.setdefault(f"{name} ({e['unit']})", []).append(e["rms"])
        metric_diffs: dict[str, list[float]] = {}
        for r in mine:
            for name, m in r["metrics"].items():
                metric_diffs.setdefault(f"{name} ({m['unit']})", []).append(
                    abs(m["resimulated"] - m["recorded"])
                )
        out[scen] = {
            "logs": len(mine),
            "stream_rms": {k: statistics.median(v) for k, v in sorted(streams.items())},
            "duration_abs_err_s": statistics.median(
                abs(r["duration_s"]["resimulated"] - r["duration_s"]["recorded"]) for r in mine
            ),
            "metric_abs_diff": {k: statistics.median(v) for k, v in sorted(metric_diffs.items())},
        }
    return out


__all__ = ["fidelity_summary", "recorded_pipeline", "replay_fidelity", "stream_error"]
