"""Small synthetic logs for the demo, the benchmarks and the tests.

Not a study scenario (those live in ``replay/studies/``): just plausible, smooth
signals of the canonical kinds, seeded, so that files written from them compress like
real sensor data and every run makes the same bytes.
"""

from __future__ import annotations

import numpy as np

from ..log import (
    EPOCH_NS,
    POSE_COLUMNS,
    POSE_UNITS,
    WRENCH_COLUMNS,
    WRENCH_UNITS,
    Event,
    Log,
    Segment,
    Stream,
)


def _wrench(rng: np.random.Generator, t_s: np.ndarray, gain: float) -> np.ndarray:
    phase = rng.uniform(0, 2 * np.pi, size=6)
    freq = rng.uniform(0.1, 0.8, size=6)
    base = np.sin(2 * np.pi * freq * t_s[:, None] + phase) * np.array([8, 8, 4, 0.5, 0.5, 0.3]) * gain
    # sensor noise, quantised like a 16-bit F/T sensor (about 1/64 N) so data compresses as real data does
    noise = np.round(rng.normal(0, 0.05, size=base.shape) * 64) / 64
    return base + noise


def _pose(rng: np.random.Generator, t_s: np.ndarray) -> np.ndarray:
    centre = rng.uniform(-0.2, 0.2, size=3) + np.array([0.5, 0.0, 0.2])
    pos = centre + 0.1 * np.stack([np.sin(0.3 * t_s), np.cos(0.2 * t_s), 0.2 * np.sin(0.5 * t_s)], axis=1)
    yaw = 0.5 * np.sin(0.1 * t_s)
    quat = np.stack([np.zeros_like(yaw), np.zeros_like(yaw), np.sin(yaw / 2), np.cos(yaw / 2)], axis=1)
    return np.concatenate([pos, quat], axis=1)


def comanipulation_like(
    duration_s: float = 60.0,
    seed: int = 0,
    wrench_hz: float = 1000.0,
    pose_hz: float = 100.0,
    log_id: str = "synthetic",
) -> Log:
    """Two wrench streams (``human/wrench``, ``robot/wrench``) and an ``object/pose`` stream.

    The benchmark's log: with the defaults, two 1 kHz wrench streams and a 100 Hz pose
    stream, plus a few events and label segments so that every part of a ``Log`` is used.
    """
    rng = np.random.default_rng(seed)
    n_w = int(round(duration_s * wrench_hz))
    n_p = int(round(duration_s * pose_hz))
    t_w = EPOCH_NS + np.round(np.arange(n_w) * (1e9 / wrench_hz)).astype(np.int64)
    t_p = EPOCH_NS + np.round(np.arange(n_p) * (1e9 / pose_hz)).astype(np.int64)
    tw_s = (t_w - EPOCH_NS) / 1e9
    human = _wrench(rng, tw_s, 1.0)
    robot = -0.8 * human + _wrench(rng, tw_s, 0.2)
    streams = [
        Stream("human/wrench", t_w, human, WRENCH_COLUMNS, WRENCH_UNITS, "human_ft"),
        Stream("robot/wrench", t_w, robot, WRENCH_COLUMNS, WRENCH_UNITS, "robot_ft"),
        Stream("object/pose", t_p, _pose(rng, (t_p - EPOCH_NS) / 1e9), POSE_COLUMNS, POSE_UNITS, "world"),
    ]
    end = EPOCH_NS + int(duration_s * 1e9)
    third = (end - EPOCH_NS) // 3
    events = [Event(EPOCH_NS, "trial_start", {"target": "A"}), Event(end, "trial_end", {})]
    segments = [
        Segment(EPOCH_NS, EPOCH_NS + third, "WH", "synthetic"),
        Segment(EPOCH_NS + third, EPOCH_NS + 2 * third, "CD", "synthetic"),
        Segment(EPOCH_NS + 2 * third, end, "WH", "synthetic"),
    ]
    meta = {
        "log_id": log_id,
        "scenario": "synthetic",
        "participant": 1,
        "trial": 1,
        "condition": "demo",
        "seed": seed,
    }
    return Log.from_streams(streams, events, segments, meta)


def write_fixtures(folder: str) -> list[str]:
    """The bundled fixtures: a short co-manipulation-like log as MCAP and as a wide CSV."""
    from pathlib import Path

    from ..readers.writers import write_mcap

    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    log = comanipulation_like(2.0, seed=1, log_id="fixture-comanip")
    write_mcap(log, out / "comanip_short.mcap")
    # the same human wrench as a plain sensor export: seconds and Fx..Tz columns
    w = log["human/wrench"]
    lines = ["time,Fx,Fy,Fz,Tx,Ty,Tz"]
    lines += [
        ",".join([f"{(t - EPOCH_NS) / 1e9:.3f}"] + [f"{v:.6f}" for v in row])
        for t, row in zip(w.t_ns, w.values, strict=True)
    ]
    (out / "ft_sensor_export.csv").write_text("\n".join(lines) + "\n")
    return [str(out / "comanip_short.mcap"), str(out / "ft_sensor_export.csv")]


if __name__ == "__main__":  # python -m replay.testing.synthetic FOLDER
    import sys

    for path in write_fixtures(sys.argv[1] if len(sys.argv) > 1 else "fixtures"):
        print(path)
