"""Speed of the co-manipulation pipelines (issue #5): prints numbers, writes nothing.

    .venv/bin/python benchmarks/comanip_speed.py [--model M.skops] [--participants 2] [--repeats 3]

1. Open loop: a 60 s log (testing trials end to end: 1 kHz wrenches, 125 Hz pose) replayed at
   125 Hz through each pipeline's vectorised path (and the step path for comparison); log
   seconds per wall second (target for comanip-ml: >= 500).
2. Closed loop: testing trials (Ts-S1..Ts-S5 for ``--participants`` participants) re-simulated
   at 125 Hz with ``run_closed_loop``: microseconds per tick and x real time per mode and in
   aggregate over the four modes (the test phase's target: >= 100), and where a tick's time goes
   (world.observe, human.act, pipeline.step, world.step; the rest is the engine's recording).

Without ``--model`` a Random Forest of the study's larger size (50 trees, depth 10) is trained
on 2 participants' training trials first (``replay.studies.comanipulation.bench.train_model``). Every
figure is the best of ``--repeats`` runs (the machines are shared; the best is the least
disturbed).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from replay.engine import run_closed_loop, run_open_loop
from replay.pipelines import make_pipeline
from replay.pipelines.base import Context
from replay.studies.comanipulation.bench import long_log, train_model
from replay.studies.comanipulation.scenario import closed_loop_setup

MODES = ("comanip-ml", "comanip-rb", "comanip-unyielding", "comanip-passive")


def best(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def open_loop(model: str, repeats: int) -> None:
    log = long_log(60.0)
    span = (log.end_ns - log.start_ns) / 1e9
    print(f"open loop: a {span:.1f} s log, {len(log['human/wrench'])} wrench samples, 125 Hz ticks")
    for name in MODES:
        pipe = make_pipeline(name, **({"model": model} if name == "comanip-ml" else {}))
        fast = best(lambda p=pipe: run_open_loop(log, p, 125.0), repeats)
        slow = best(lambda p=pipe: run_open_loop(log, p, 125.0, vectorised=False), 1)
        line = f"  {name:20s} vectorised x{span / fast:6.0f} real time ({fast * 1e3:5.1f} ms)"
        print(f"{line}   step by step x{span / slow:4.0f}")


def closed_loop(model: str, participants: int, repeats: int) -> None:
    print(f"closed loop: testing trials Ts-S1..Ts-S5 x {participants} participants at 125 Hz")
    total_sim = total_wall = 0.0
    for name in MODES:
        pipe = make_pipeline(name, **({"model": model} if name == "comanip-ml" else {}))
        sim = wall = 0.0
        ticks = 0
        parts = np.zeros(4)
        for p in range(1, participants + 1):
            for trial in range(1, 6):
                meta = {"scenario": "comanipulation", "participant": p, "trial": trial, "condition": "test:x"}

                def one(meta=meta, pipe=pipe):
                    world, human, task = closed_loop_setup(meta, 0)
                    return run_closed_loop(world, human, pipe, task, 125.0, seed=1, max_s=91, metadata=meta)

                n = len(one().world["object/pose"])
                wall += best(one, repeats)
                sim += n * 0.008
                ticks += n
                parts += instrumented(meta, pipe) * n
        total_sim, total_wall = total_sim + sim, total_wall + wall
        us = wall / ticks * 1e6
        o, h, s, w = parts / ticks
        print(
            f"  {name:20s} {us:6.1f} us/tick  x{sim / wall:5.0f} real time | observe {o:4.1f} human {h:4.1f} "
            f"pipeline {s:5.1f} step {w:4.1f} engine {us - o - h - s - w:5.1f} us"
        )
    agg = total_sim / total_wall
    print(f"  aggregate over the four modes: x{agg:.0f} real time ({total_sim:.0f} s simulated)")


def instrumented(meta: dict, pipe) -> np.ndarray:
    """Mean microseconds per tick of the four calls of a closed-loop tick, outside the engine."""
    pc = time.perf_counter_ns
    world, human, task = closed_loop_setup(meta, 0)
    ctx = Context(task, meta, np.random.default_rng(1), 8_000_000)
    s = world.reset(ctx)
    human.reset(ctx)
    pipe.reset(ctx)
    acc, n = np.zeros(4), 0
    while True:
        a = pc()
        obs = world.observe(s)
        b = pc()
        act = human.act(obs.t_ns, obs)
        c = pc()
        _, cmd = pipe.step(obs.t_ns, obs)
        d = pc()
        if world.done(s):
            break
        s = world.step(s, cmd, act, 8_000_000)
        e = pc()
        acc += (b - a, c - b, d - c, e - d)
        n += 1
    return acc / n / 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="", help="a model file (default: train a 50-tree forest)")
    ap.add_argument("--participants", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        model = args.model or train_model(Path(tmp))["comanip-ml"]["model"]
        open_loop(model, args.repeats)
        closed_loop(model, args.participants, args.repeats)


if __name__ == "__main__":
    main()
