"""Replay, then hand over: a recording replayed up to a moment, then continued in closed loop.

``run_hand_over(log, pipeline, setup, from_s)`` runs in two phases on one tick grid that starts at
the log's first sample:

1. **Replay** (ticks before ``from_s``): the pipeline steps through the recording as in open loop
   (a zero-order hold of the streams it reads); its decisions are recorded, but the world is the
   recording, with the recorded robot.
2. **Hand-over** (from the first tick at or after ``from_s``): the scenario's ``hand_over`` setup
   rebuilds the world's state from the log at that tick, and a human model that continues from
   there (its plan from the recording before the tick, its parameters fitted to the participant's
   recordings by ``replay fit-partner``, or the scenario's own simulated participant); the world is
   then stepped with the new pipeline's commands, as ``run_closed_loop`` steps it.

The run's ``world`` log is the recording before the hand-over tick joined to the re-simulated world
after it: a stream both have is one stream at the tick rate (the recording sampled at the replayed
ticks, then the re-simulation); both logs carry a ``hand_over`` event at the tick, and
their metadata names it (``hand_over_s``, seconds from the log's start; ``partner_sha256``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from .engine import (
    HumanModel,
    World,
    _context,
    _Recorder,
    closed_run,
    closed_steps,
    observe_block,
    tick_ns,
)
from .log import Event, Log, Stream
from .pipelines.base import Observation, Pipeline
from .run import Run

HAND_OVER_EVENT = "hand_over"


@dataclass(frozen=True)
class HandOver:
    """A recording's world at the hand-over tick, ready to be stepped in closed loop.

    ``state`` is the world's state rebuilt from the log at the tick (its time is the tick, ns on
    the log's clock); ``human`` continues the recorded person from there; ``task`` is the task
    description the pipeline receives (``Context.scenario``)."""

    world: World[Any, Any]
    human: HumanModel[Any]
    task: dict
    state: Any


class HandOverSetup(Protocol):
    """A scenario's hand-over: the world and person of ``log`` at tick ``t_ns``.

    ``partner`` is one participant's fitted parameters (name -> value, as ``replay fit-partner``
    wrote them), or None for the scenario's own simulated participant that the log's metadata names.
    ``seed`` seeds what the person does that the recording cannot say."""

    def __call__(self, log: Log, t_ns: int, partner: Mapping[str, float] | None, seed: int) -> HandOver: ...


def hand_over_tick(log: Log, from_s: float, dt: int) -> tuple[int, int]:
    """The tick grid's start (the log's first sample, ns) and the hand-over tick: the first tick at
    or after ``from_s`` seconds from that start."""
    start = log.start_ns
    if start is None:
        raise ValueError("the log is empty: nothing to hand over from")
    if from_s < 0:
        raise ValueError(f"--from must be 0 or more seconds, not {from_s}")
    end = int(log.end_ns or start)
    offset = int(round(from_s * 1e9))
    if start + offset > end:
        raise ValueError(f"--from {from_s} s is after the log's end ({(end - start) / 1e9:.3f} s)")
    return start, start + -(-offset // dt) * dt


def _replay_prefix(log: Log, pipeline: Pipeline, ticks: np.ndarray) -> list:
    """The pipeline's (intent, command) at each replayed tick, on the recording's observations."""
    block = observe_block(log, pipeline.inputs, ticks)
    names = list(block.values)
    out = []
    for i, t in enumerate(ticks.tolist()):
        seen = {n: block.values[n][i] for n in names if block.stamp_ns[n][i] >= 0}
        at = {n: int(block.stamp_ns[n][i]) for n in seen}
        out.append(pipeline.step(t, Observation(t, seen, at)))
    return out


def _joined(recorded: Log, world: list[Stream], prefix: np.ndarray, t_ns: int) -> list[Stream]:
    """The world log's streams: a stream the world observes too is the recording sampled at the
    replayed ticks (``prefix``; zero-order hold, as the pipeline saw it) followed by the re-simulated
    samples, so each stream has one rate and per-sample metrics weigh both parts alike; a stream
    only the recording has is kept as recorded up to ``t_ns``; one of another width is kept apart as
    ``<name>.sim``."""
    sim = {s.name: s for s in world}
    out = []
    for name, s in recorded.streams.items():
        after = sim.get(name)
        if after is None or after.values.shape[1:] != s.values.shape[1:]:
            out.append(s.between(int(s.t_ns[0]), t_ns) if len(s) else s)
            continue
        del sim[name]
        idx = np.searchsorted(s.t_ns, prefix, side="right") - 1
        seen = idx >= 0
        out.append(
            dataclasses.replace(
                s,
                t_ns=np.concatenate([prefix[seen], after.t_ns]),
                values=np.concatenate([s.values[idx[seen]], after.values.astype(s.values.dtype)]),
            )
        )
    return out + [
        s if s.name not in recorded.streams else dataclasses.replace(s, name=f"{s.name}.sim")
        for s in sim.values()
    ]


def run_hand_over(
    log: Log,
    pipeline: Pipeline,
    setup: HandOverSetup,
    from_s: float = 0.0,
    rate_hz: float = 100.0,
    seed: int = 0,
    max_s: float = 30.0,
    partner: Mapping[str, float] | None = None,
    partner_sha256: str = "",
) -> Run:
    """Replay ``log`` through ``pipeline`` for ``from_s`` seconds, then hand over to the closed loop
    ``setup`` builds, until the world is done or ``max_s`` seconds from the log's start.

    The generator seeded from ``seed`` is shared in a fixed order (world, human, pipeline reset; the
    replayed ticks; then per tick observe, human, pipeline, step), so a run is reproducible."""
    dt = tick_ns(rate_hz)
    start, t_hand = hand_over_tick(log, from_s, dt)
    hand = setup(log, t_hand, dict(partner) if partner is not None else None, seed)
    if getattr(hand.state, "t_ns", t_hand) != t_hand:
        raise ValueError(f"the hand-over state is at {hand.state.t_ns} ns, not at the tick {t_hand} ns")
    meta = dict(log.metadata)
    ctx = _context(meta, hand.task, seed, dt)
    hand.world.reset(ctx)  # its own set-up (its generator); the state is the recording's
    hand.human.reset(ctx)
    pipeline.reset(ctx)
    prefix = np.arange(start, t_hand, dt, dtype=np.int64)
    decided = _replay_prefix(log, pipeline, prefix)
    n_max = max(int((start + int(max_s * 1e9) - t_hand) // dt) + 1, 1)
    rows, ticks, intents, state = closed_steps(hand.world, hand.human, pipeline, hand.state, dt, n_max)
    tk = np.concatenate([prefix, np.asarray(ticks, dtype=np.int64)])
    goals = tuple(hand.task.get("objects", {}))
    rec = _Recorder(tk, goals)
    for i, (intent, cmd) in enumerate([*decided, *intents]):
        rec.put(i, intent, cmd)
    streams, events = rec.streams()
    columns = getattr(hand.world, "columns", {})
    sim_ticks = np.asarray(ticks, dtype=np.int64)
    sim = [
        Stream(
            name,
            sim_ticks[-len(r) :],
            np.stack(r),
            *columns.get(name, (tuple(f"v{i}" for i in range(len(r[0]))),)),
        )
        for name, r in sorted(rows.items())
    ]
    marker = Event(
        t_hand, HAND_OVER_EVENT, {"from_s": (t_hand - start) / 1e9, "partner_sha256": partner_sha256}
    )
    # what happened up to the tick is the recording's; the world's own events come after it (a state
    # rebuilt from the log may hold the earlier ones too: they are not counted twice)
    recorded_events = [e for e in log.events if e.t_ns <= t_hand]
    world_events = [e for e in getattr(hand.world, "events", lambda s: [])(state) if e.t_ns > t_hand]
    mark = {"hand_over_s": (t_hand - start) / 1e9, "partner_sha256": partner_sha256}
    world_log = Log.from_streams(
        _joined(log, sim, prefix, t_hand),
        [*recorded_events, marker, *world_events],
        log.between(start, t_hand).segments,  # labels describe the recording: up to the tick
        metadata={**meta, "mode": "closed", **mark},
    )
    outputs = Log.from_streams(streams, [*events, marker])
    return closed_run(pipeline, seed, rate_hz, goals, meta, outputs, world_log, mark)


__all__ = ["HAND_OVER_EVENT", "HandOver", "HandOverSetup", "hand_over_tick", "run_hand_over"]
