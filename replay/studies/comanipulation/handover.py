"""A co-manipulation log continued in closed loop from a tick (``replay run LOG --closed-loop --from S``).

The world at the tick comes from the log: the box's position and velocity (``object/pose``,
``object/twist``; m, m/s, world frame) and the servo's acceleration over the period that ends at the
tick (from the velocity's change), the human's force (``human/wrench`` fx, fy, fz, N, and the wrist's
own yaw torque ``tz − r_x fy``, N·m), the robot's active force (``robot/active_wrench``, N, where the
log has it), the ground truth (``truth/pattern``), and the display's progress from the events up to
the tick: the sub-task (``subtask_end``), the target shown within it (``target_shown``), since when
the box is in the final parking zone (``parking_entered`` / ``parking_left``) and whether the trial
has ended (``trial_end``). The world counts its control ticks and its time limit from the log's
first sample.

The person continues from where the recording leaves it: the model (``ComanipHuman``) is replayed
on the recording up to the tick (``fit.replay``: the recorded box and display drive it, its aims
are where the recording shows the box came to rest), and its plan and perception state (adopted and
pending targets, aim, time to go, planned acceleration, the delayed percept, the felt partner
force) are handed to a fresh person through ``resume``. Its tremor state is what the recorded force
shows beyond the model's own at the tick, so the force carries on from the recorded one. Its
parameters are the fitted ones (``partner``, from ``replay fit-partner``) over the simulated
participant that the log's metadata names (all of them, without a partner file); its adaptation
state is the trial's.

What a recording cannot give: the aims of movements not yet begun (drawn from the person's own
endpoint error, as in a closed loop), the sensors' offsets and noise after the tick (the world's own
draw), and the recorded robot controller's internal state (the new pipeline carries on from its own
replay of the recording up to the tick: ``run_hand_over`` steps it through the recorded streams).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from replay.handover import HandOver
from replay.log import Log

from .fit import params_from, recording, replay
from .human import ComanipHuman
from .scenario import closed_loop_setup
from .world import CONTROL_DT_NS, TRUTH_NONE, ComanipWorld, WorldState


def _at(log: Log, name: str, t_ns: int) -> np.ndarray | None:
    """A stream's last sample (a row) stamped at or before ``t_ns``; None without one."""
    s = log.streams.get(name)
    if s is None or not len(s) or s.t_ns[0] > t_ns:
        return None
    return np.asarray(s.values[int(np.searchsorted(s.t_ns, t_ns, side="right")) - 1], dtype=float)


def _display(log: Log, world: ComanipWorld, t_ns: int) -> tuple[int, int, int, bool]:
    """The display's progress at ``t_ns`` from the events up to it: the sub-task, the shown
    target's place in it, when the box entered the final parking zone (ns, -1: outside) and
    whether the trial has ended."""
    before = [e for e in log.events if e.t_ns <= t_ns]
    last = len(world.subtasks) - 1
    subtask = min(sum(e.kind == "subtask_end" for e in before), last)
    shown = sum(e.kind == "target_shown" and int(e.data.get("subtask", -1)) == subtask for e in before)
    since = -1
    for e in before:
        if e.kind == "parking_entered" and int(e.data.get("subtask", subtask)) == subtask:
            since = int(e.t_ns)
        elif e.kind in ("parking_left", "subtask_end"):
            since = -1
    finished = any(e.kind == "trial_end" for e in before)
    return subtask, max(0, min(shown - 1, len(world.subtasks[subtask]) - 1)), since, finished


def world_state(log: Log, world: ComanipWorld, t_ns: int, lever_m: float) -> WorldState:
    """The world's state at tick ``t_ns`` rebuilt from the log (see the module text)."""
    pose, twist = _at(log, "object/pose", t_ns), _at(log, "object/twist", t_ns)
    if pose is None or twist is None:
        raise ValueError("the log has no box state (object/pose, object/twist) at the hand-over tick")
    prev = _at(log, "object/twist", t_ns - CONTROL_DT_NS)
    period = CONTROL_DT_NS / 1e9
    ax, ay = (
        ((twist[0] - prev[0]) / period, (twist[1] - prev[1]) / period) if prev is not None else (0.0, 0.0)
    )
    h = _at(log, "human/wrench", t_ns)
    fh = (
        (float(h[0]), float(h[1]), float(h[2]), float(h[5] - lever_m * h[1])) if h is not None else (0.0,) * 4
    )
    r = _at(log, "robot/active_wrench", t_ns)
    fr = (float(r[0]), float(r[1])) if r is not None else (0.0, 0.0)
    truth = _at(log, "truth/pattern", t_ns)
    subtask, shown, since, finished = _display(log, world, t_ns)
    return WorldState(
        int(t_ns), float(pose[0]), float(pose[1]), float(twist[0]), float(twist[1]), fh, fr, subtask, shown,
        since, int(truth[0]) if truth is not None else TRUTH_NONE, finished,
        tuple(e for e in log.events if e.t_ns <= t_ns), float(ax), float(ay),
    )  # fmt: skip


def hand_over(log: Log, t_ns: int, partner: Mapping[str, float] | None, seed: int) -> HandOver:
    """The world's state and the person of ``log`` at tick ``t_ns`` (``Scenario.hand_over``)."""
    meta = dict(log.metadata)
    world0, drawn, task = closed_loop_setup(meta, seed)
    start = int(log.start_ns if log.start_ns is not None else t_ns)
    world = ComanipWorld(world0.layout, world0.scenario, t0_ns=start)
    params = drawn.params if partner is None else params_from(dict(partner), base=drawn.params)
    rec = recording(str(meta.get("log_id", "the log")), log)
    replayed, _ = replay(params, rec, until_ns=t_ns)
    resume = replayed.snapshot()
    lever = world.lever_h[0]
    h = _at(log, "human/wrench", t_ns)
    if h is not None:  # the tremor: what the recorded force shows beyond the model's own
        n = list(resume["n"])
        n[0], n[1] = float(h[0]) - replayed.fx, float(h[1]) - replayed.fy
        n[2] = float(h[2]) - params.lift_n
        n[3] = float(h[5] - lever * h[1])
        resume["n"] = [v if math.isfinite(v) else 0.0 for v in n]
    locations = world.layout.locations[world.scenario.phase]
    human = ComanipHuman(params, locations, drawn.compensation, resume=resume)
    state = world_state(log, world, t_ns, lever)
    return HandOver(world, human, task, state)


__all__ = ["hand_over", "world_state"]
