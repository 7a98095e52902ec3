"""``replay bench``'s pick-and-place section: the four-field DNF architecture against real time.

1. Single trial: one trial's four coupled fields (``paper`` preset, Euler step 20 ms of log time,
   noise on) stepped over ``seconds`` of log time, with the stimuli of synthesised trials' hands
   and objects computed beforehand; log seconds per wall second, median of ``repeats``
   (target: at least 100).
2. Batch: ``trials`` trials (default 200, each its own noise seed) advanced together, one numpy
   call per operation for all of them; trial-seconds per wall second, and that throughput per
   trial against the single trial's (target: at least 10x).

Timings are of the fields only (stimuli prepared, no engine, no world), on this machine's CPU,
with BLAS limited to one thread.
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from replay.bench import BenchSection


def _stimuli(n_logs: int, steps: int, dt_ms: float) -> np.ndarray:
    """(steps, 4, n_logs, N) inputs from synthesised trials (hand path held after a trial's end):
    field-major, so that a step's (B, 4, N) stimuli are a transposed view."""
    from replay.pipelines import dnf
    from replay.pipelines.pick_and_place import PRESENT_M, field_position_cm

    from .scenario import OBJECTS, synthesize

    homes = np.array([OBJECTS[k] for k in sorted(OBJECTS)])
    slots = field_position_cm(homes[:, 1])
    params = dnf.PRESETS["paper"]
    out = np.zeros((steps, len(dnf.FIELDS), n_logs, dnf.N_SAMPLES))
    for i in range(n_logs):
        log = synthesize(participant=1 + i % 10, trial=1 + i // 10, seed=0, ik=False)
        t = log.start_ns + (np.arange(steps) * dt_ms * 1e6).astype(np.int64)
        hand_s = log["hand/pose"]
        hand = hand_s.values[np.clip(np.searchsorted(hand_s.t_ns, t, side="right") - 1, 0, None), :3]
        present = np.ones((steps, len(homes)), dtype=bool)
        for j, k in enumerate(sorted(OBJECTS)):
            s = log[f"objects/{k}/pose"]
            pos = s.values[np.clip(np.searchsorted(s.t_ns, t, side="right") - 1, 0, None), :3]
            present[:, j] = np.linalg.norm(pos - homes[j], axis=1) < PRESENT_M
        out[:, 0, i] = dnf.hand_stimulus(
            hand, float(homes[:, 0].mean()), float(homes[:, 2].mean()), params.hand_sigma, params
        )
        out[:, 1, i] = dnf.object_stimulus(present, slots, params)
    return out


def pick_and_place_benchmark(
    seconds: float = 10.0, trials: int = 200, repeats: int = 3, dt_ms: float = 20.0, progress: bool = True
) -> dict[str, Any]:
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1, user_api="blas"):
        # one BLAS thread: the products are small, and BLAS threads fighting over shared cores made
        # the batch several times slower
        return _benchmark(seconds, trials, repeats, dt_ms, progress)


def _benchmark(seconds: float, trials: int, repeats: int, dt_ms: float, progress: bool) -> dict[str, Any]:
    from replay.pipelines import dnf

    say = (lambda m: print(m, file=sys.stderr)) if progress else (lambda m: None)
    steps = int(round(seconds * 1000 / dt_ms))
    say("  synthesising trials for the fields' inputs")
    base = _stimuli(min(10, trials), steps, dt_ms)
    params = dnf.PRESETS["paper"]
    single, batch = [], []
    for r in range(repeats):
        say(f"  single trial {r + 1}/{repeats}")
        arch = dnf.Architecture(params, (0,), True, dt_ms)
        state, stim = arch.reset(), base[:, :, :1].transpose(0, 2, 1, 3)
        t0 = time.perf_counter()
        for k in range(steps):
            state = arch.step(state, stim[k])
        single.append(seconds / (time.perf_counter() - t0))
        say(f"  batch of {trials} trials {r + 1}/{repeats}")
        arch = dnf.Architecture(params, tuple(range(trials)), True, dt_ms)
        pick = np.arange(trials) % base.shape[2]
        state = arch.reset()
        t0 = time.perf_counter()
        for k in range(steps):
            state = arch.step(state, base[k][:, pick].transpose(1, 0, 2))  # (B, 4, N), field-major
        batch.append(trials * seconds / (time.perf_counter() - t0))
    s, b = statistics.median(single), statistics.median(batch)
    return {
        "preset": "paper",
        "dt_ms": dt_ms,
        "log_s_per_trial": seconds,
        "steps": steps,
        "trials": trials,
        "repeats": repeats,
        "single_x_realtime": round(s, 1),
        "batch_trial_s_per_wall_s": round(b, 1),
        "batch_x_realtime_per_trial": round(b / trials, 2),
        "batch_vs_single_throughput": round(b / s, 2),
    }


def summary_lines(p: dict[str, Any]) -> list[str]:
    return [
        f"pick-and-place DNF (four fields, {p['preset']} preset, Euler step {p['dt_ms']} ms, "
        f"{p['log_s_per_trial']} s of log time, median of {p['repeats']}):",
        f"  one trial:            x{p['single_x_realtime']} real time (target x100)",
        f"  {p['trials']} trials as a batch: {p['batch_trial_s_per_wall_s']} trial-s per wall s, "
        f"x{p['batch_vs_single_throughput']} the single trial's throughput (target x10)",
    ]


def _section(work: Path, progress: bool) -> dict[str, Any]:
    return pick_and_place_benchmark(progress=progress)


#: the study's section of ``replay bench`` (entry point ``hrc_replay.bench``)
SECTION = BenchSection("pick_and_place", "pick-and-place DNF benchmark", _section, summary_lines)
