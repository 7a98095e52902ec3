"""Tiny co-transport-like logs for the policy tests, independent of the real scenario's speed.

A point object (the shared load) moves in the table plane under pure admittance
(m·dv/dt = F_xy − b·v) while a "person" pushes it toward targets that switch twice per trial,
with a PD force (saturated) plus sensor noise. Streams follow the log contract of
docs/spec: ``human/wrench`` and ``robot/wrench`` (the wrist sensor the policies read; here the
same push with its own noise) at 1 kHz (world frame, N and N·m), ``robot/state`` at 100 Hz
(x y z and the first two columns of R(world←ee), a slow yaw) and, on request, ``camera/top``
at 15 Hz (a 24×24 blob image). Force leads motion, so force history predicts future positions.
"""

from __future__ import annotations

import numpy as np

from replay.log import WRENCH_COLUMNS, WRENCH_UNITS, Event, Log, Stream

STATE_COLUMNS = ("x", "y", "z", "r11", "r21", "r31", "r12", "r22", "r32")
Z_M = 0.10
MASS_KG, DAMPING, STIFF, DAMP_H, F_MAX = 4.0, 25.0, 60.0, 12.0, 15.0


def make_log(
    seed: int,
    trial: int = 1,
    participant: int = 1,
    duration_s: float = 3.0,
    split: str | None = "train",
    images: bool = False,
) -> Log:
    """One synthetic demonstration; the same arguments give the same log."""
    rng = np.random.default_rng([seed, participant, trial])
    dt, n = 1e-3, int(round(duration_s * 1000)) + 1
    targets = rng.uniform(-0.25, 0.25, size=(3, 2))
    switch = (np.arange(n) * 3) // n  # index of the current target at each ms
    p, v = np.zeros(2), np.zeros(2)
    pos, force = np.empty((n, 2)), np.empty((n, 2))
    for i in range(n):
        f = STIFF * (targets[switch[i]] - p) - DAMP_H * v
        norm = float(np.hypot(*f))
        if norm > F_MAX:
            f *= F_MAX / norm
        pos[i], force[i] = p, f
        v = v + dt * (f - DAMPING * v) / MASS_KG
        p = p + dt * v
    t_ns = np.arange(n, dtype=np.int64) * 1_000_000
    wrench = np.zeros((n, 6))
    wrench[:, :2] = force
    sensed = wrench + rng.normal(0.0, 0.3, size=(n, 6))
    wrench += rng.normal(0.0, 0.3, size=(n, 6))
    streams = [
        Stream("human/wrench", t_ns, wrench, WRENCH_COLUMNS, WRENCH_UNITS, "world"),
        Stream("robot/wrench", t_ns, sensed, WRENCH_COLUMNS, WRENCH_UNITS, "world"),
    ]
    k = np.arange(0, n, 10)
    yaw = 0.2 * np.sin(0.5 * t_ns[k] * 1e-9 + trial)
    c, s = np.cos(yaw), np.sin(yaw)
    state = np.column_stack([pos[k], np.full(len(k), Z_M), c, s, 0 * c, -s, c, 0 * c])
    streams.append(Stream("robot/state", t_ns[k], state, STATE_COLUMNS, ("m",) * 3 + ("1",) * 6, "world"))
    if images:
        ic = np.arange(0, n, 1000 / 15).astype(int)
        g = np.linspace(-0.3, 0.3, 24)
        gx, gy = np.meshgrid(g, g, indexing="ij")
        img = np.exp(
            -((gx[None] - pos[ic, 0, None, None]) ** 2 + (gy[None] - pos[ic, 1, None, None]) ** 2) / 0.005
        )
        cols = tuple(f"px[{j}]" for j in range(576))
        streams.append(Stream("camera/top", t_ns[ic], img.reshape(len(ic), 576), cols))
    changes = np.flatnonzero(np.diff(switch, prepend=-1))
    events = [Event(0, "trial_start")]
    events += [
        Event(int(t_ns[i]), "target", {"index": int(switch[i]), "x": float(targets[switch[i], 0]), "y": 0.0})
        for i in changes
    ]
    events.append(Event(int(t_ns[-1]), "trial_end"))
    meta = {
        "scenario": "cotransport",
        "participant": participant,
        "trial": trial,
        "seed": seed,
        "log_id": f"cotransport-p{participant:02d}-t{trial:03d}",
    }
    if split is not None:
        meta["split"] = split
    return Log.from_streams(streams, events, metadata=meta)


def make_logs(n: int, seed: int = 0, duration_s: float = 3.0, split: str | None = "train", **kw) -> list[Log]:
    """``n`` logs, trials 1..n of participant 1."""
    return [make_log(seed, trial=t, duration_s=duration_s, split=split, **kw) for t in range(1, n + 1)]
