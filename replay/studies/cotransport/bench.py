"""``replay bench``'s co-transport section: chunk inference latency and closed-loop speed.

1. Models: ACT, ACT_force and AFC in the preset's configuration, trained for ``train_steps``
   steps on two demonstrations (latency depends on the architecture, not on how well the
   weights are trained), written and loaded back as model files.
2. Chunk inference latency: ``Policy.predict_chunk`` (normalise, one forward pass with z = 0,
   de-normalise) on ``predictions`` inputs taken from a demonstration, on one torch thread as the
   pipelines run it; wall-clock milliseconds, median and interquartile range, after a few warm-up calls.
   The study's loop re-plans every 10 frames (0.2 s), so a chunk must come well within that.
3. Closed-loop real time: ``trials`` of the preset's trial plans re-simulated with each model
   driving the robot (``run_closed_loop`` at 50 Hz, the world's physics at 1 kHz); simulated
   seconds per wall second.

Wall-clock numbers are not reproducible: they live here, never in result files.
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path
from typing import Any

from replay.bench import BenchSection

PIPELINES = {"act": "act", "act-force": "act_force", "afc": "afc"}


def _say(progress: bool, msg: str) -> None:
    if progress:
        print(msg, file=sys.stderr, flush=True)


def _quartiles(ms: list[float]) -> tuple[float, float, float]:
    q1, med, q3 = statistics.quantiles(ms, n=4, method="inclusive")
    return q1, med, q3


def train_models(folder: Path, steps: int = 2) -> dict[str, str]:
    """Model files of the three policies (preset configuration, ``steps`` steps on two demos)."""
    from replay.learn.act.config import PolicyConfig
    from replay.learn.act.train import train_policy

    from .scenario import synthesize
    from .training import steps_and_config

    _, overrides = steps_and_config()
    logs = [synthesize(1, t, seed=0, condition="demo") for t in (1, 2)]
    return {
        name: str(
            train_policy(
                logs, PolicyConfig(model=model, **overrides), folder / f"{model}.pt", steps, progress=False
            )["model"]
        )
        for name, model in PIPELINES.items()
    }


def chunk_latency(model_file: str, predictions: int = 100, warmup: int = 5) -> dict[str, float]:
    """Wall-clock ms of ``predict_chunk`` on inputs from a demonstration: median, q1, q3, IQR."""
    import numpy as np

    from replay.learn.act.data import frames_from_log
    from replay.learn.act.model_file import load_policy, one_thread

    from .scenario import synthesize

    policy = load_policy(model_file)
    cfg = policy.cfg
    fr = frames_from_log(synthesize(2, 3, seed=0, condition="demo"), cfg, False)
    n = len(fr["state"])
    ks = np.linspace(0, n - 1, predictions + warmup).astype(int)
    ms = []
    with one_thread():  # as the pipelines predict
        for i, k in enumerate(ks):
            hist = fr["force"][np.maximum(np.arange(k - cfg.force_window + 1, k + 1), 0)]
            t0 = time.perf_counter()
            policy.predict_chunk(fr["state"][k], hist)
            if i >= warmup:
                ms.append(1e3 * (time.perf_counter() - t0))
    q1, med, q3 = _quartiles(ms)
    return {
        "median_ms": round(med, 2),
        "q1_ms": round(q1, 2),
        "q3_ms": round(q3, 2),
        "iqr_ms": round(q3 - q1, 2),
    }


def closed_loop_speed(name: str, model_file: str, trials: int = 2) -> dict[str, float]:
    """Simulated seconds per wall second of ``trials`` plan trials (participant 1, 101..) with
    pipeline ``name`` driving the robot."""
    from replay.engine import run_closed_loop
    from replay.pipelines import make_pipeline
    from replay.scenarios import closed_loop_for

    from .scenario import synthesize

    simulated, wall = 0.0, 0.0
    for t in range(101, 101 + trials):
        meta = dict(synthesize(1, t, seed=0, condition="plan").metadata)
        scen, world, human, task = closed_loop_for(meta, 0)
        pipe = make_pipeline(name, model=model_file)
        t0 = time.perf_counter()
        run = run_closed_loop(world, human, pipe, task, scen.rate_hz, 0, scen.max_s, meta)
        wall += time.perf_counter() - t0
        w = run.world
        simulated += ((w.end_ns or 0) - (w.start_ns or 0)) / 1e9
    return {
        "simulated_s": round(simulated, 1),
        "wall_s": round(wall, 2),
        "x_realtime": round(simulated / wall, 2),
    }


def cotransport_benchmark(
    work: Path, predictions: int = 100, trials: int = 2, train_steps: int = 2, progress: bool = True
) -> dict[str, Any]:
    """Per model: chunk latency (ms: median, quartiles, IQR) and closed-loop real-time factor."""
    from replay.learn.act.config import PolicyConfig

    from .training import steps_and_config

    cfg = PolicyConfig(model="afc", **steps_and_config()[1])
    _say(
        progress, "  co-transport: the three models, trained briefly (latency does not depend on the weights)"
    )
    files = train_models(work / "models", train_steps)
    out: dict[str, Any] = {"predictions": predictions, "trials": trials, "models": {}}
    for name, path in files.items():
        _say(progress, f"  co-transport {name}: {predictions} chunk predictions, {trials} closed-loop trials")
        out["models"][name] = {
            "latency": chunk_latency(path, predictions),
            "closed_loop": closed_loop_speed(name, path, trials),
        }
    out["config"] = {"width": cfg.width, "chunk": cfg.chunk, "execute": cfg.execute}
    return out


def summary_lines(c: dict[str, Any]) -> list[str]:
    lines = [
        f"co-transport (width {c['config']['width']}, chunk {c['config']['chunk']}, re-plan every "
        f"{c['config']['execute']} frames; {c['predictions']} predictions, {c['trials']} closed-loop trials):"
    ]
    for name, m in c["models"].items():
        lat, cl = m["latency"], m["closed_loop"]
        lines.append(
            f"  {name:<10} chunk {lat['median_ms']:.1f} ms (IQR {lat['q1_ms']:.1f}-{lat['q3_ms']:.1f}), "
            f"closed loop x{cl['x_realtime']} real time"
        )
    return lines


def _section(work: Path, progress: bool) -> dict[str, Any]:
    return cotransport_benchmark(work, progress=progress)


#: the study's section of ``replay bench`` (entry point ``hrc_replay.bench``)
SECTION = BenchSection(
    "cotransport", "co-transport benchmark (chunk latency, closed loop)", _section, summary_lines
)
