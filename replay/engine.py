"""The deterministic replay loop: open loop (log in, decisions out) and closed loop.

Time is a virtual clock at a fixed tick (``dt_ns = round(1e9 / rate_hz)``), never wall
time; the only randomness is the run's ``numpy.random.Generator`` seeded from ``seed``.

Observations are a zero-order hold: at tick ``t`` a pipeline sees, for each stream it
asked for, the last sample stamped ``<= t``. A sample stamped exactly at a tick is visible
at that tick, so samples of different streams with the same stamp are seen together, and
within a stream the last of equal stamps wins (the one recorded last). Streams are offered
in sorted name order. Ticks run from the first sample of any input stream to the log's end.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Protocol, TypeVar

import numpy as np

from .log import TWIST_COLUMNS, WRENCH_COLUMNS, WRENCH_UNITS, Event, Log, Stream
from .pipelines.base import (
    BatchPipeline,
    Command,
    Context,
    Intent,
    Observation,
    ObservationBlock,
    Pipeline,
)
from .run import Run, RunConfig


def tick_ns(rate_hz: float) -> int:
    if not rate_hz > 0:
        raise ValueError(f"the tick rate must be positive, not {rate_hz}")
    return int(round(1e9 / rate_hz))


def scenario_from_log(log: Log) -> dict[str, Any]:
    """The task description a pipeline gets: the log's ``scenario_description`` metadata,
    with object positions (m, world frame) filled in from ``objects/<id>/pose`` streams."""
    scenario = dict(log.metadata.get("scenario_description", {}))
    objects = dict(scenario.get("objects", {}))
    for name, s in log.streams.items():
        parts = name.split("/")
        if len(parts) == 3 and parts[0] == "objects" and parts[2] == "pose" and len(s):
            objects.setdefault(parts[1], [float(v) for v in s.values[0, :3]])
    scenario["objects"] = dict(sorted(objects.items()))
    return scenario


def observe_block(log: Log, names: Sequence[str], ticks: np.ndarray) -> ObservationBlock:
    values, stamps = {}, {}
    for name in sorted(names):
        if name not in log:
            continue
        s = log[name]
        idx = np.searchsorted(s.t_ns, ticks, side="right") - 1
        seen = idx >= 0
        v = np.full((len(ticks), s.values.shape[1]), np.nan)
        v[seen] = s.values[idx[seen]]
        st = np.full(len(ticks), -1, dtype=np.int64)
        st[seen] = s.t_ns[idx[seen]]
        values[name], stamps[name] = v, st
    return ObservationBlock(ticks, values, stamps)


def _ticks(log: Log, names: Sequence[str], dt: int) -> np.ndarray:
    present = [log[n] for n in names if n in log and len(log[n])]
    if not present:
        raise ValueError(f"the log has none of the streams the pipeline reads: {', '.join(names)}")
    start = min(int(s.t_ns[0]) for s in present)
    end = log.end_ns
    return np.arange(start, end + 1, dt, dtype=np.int64)


class _Recorder:
    """Collects intents and commands tick by tick; ``streams()`` turns them into a Run's log."""

    def __init__(self, ticks: np.ndarray, goals: Sequence[str]) -> None:
        n, g = len(ticks), len(goals)
        self.ticks, self.goals = ticks, tuple(goals)
        self.probs = np.full((n, g), np.nan)
        self.twist = np.zeros((n, 6))
        self.wrench = np.zeros((n, 6))
        self.target = np.full((n, 3), np.nan)
        self.target_id = np.full(n, -1.0)
        self.debug: dict[str, np.ndarray] = {}  # name -> (T, k), NaN on ticks without that array
        self._goal_index: dict[str, float] = {}  # a goal's first index, as goals.index gives it
        for k, goal in enumerate(self.goals):
            self._goal_index.setdefault(goal, float(k))

    def put(self, i: int, intent: Intent, cmd: Command) -> None:
        # called once a tick on the step path: each line here is paid 1,000 times a log second
        if len(intent.probs):
            self.probs[i] = intent.probs
        self.twist[i] = cmd.twist
        self.wrench[i] = cmd.wrench
        self.target[i] = cmd.target
        self.target_id[i] = self._goal_index.get(cmd.target_id, -1.0)
        if not (intent.debug or cmd.debug):
            return
        for name, arr in {**intent.debug, **cmd.debug}.items():
            row = np.atleast_1d(np.asarray(arr, dtype=np.float64)).reshape(-1)
            if name not in self.debug:
                self.debug[name] = np.full((len(self.ticks), row.size), np.nan)
            self.debug[name][i] = row

    def streams(self) -> tuple[list[Stream], list[Event]]:
        t, g = self.ticks, self.goals
        goal_idx = np.full(len(t), -1.0)
        if g:
            has = np.isfinite(self.probs).any(axis=1)
            best = np.argmax(np.nan_to_num(self.probs, nan=-np.inf), axis=1)
            goal_idx = np.where(has, best, -1).astype(float)
        out = [
            Stream("intent/probs", t, self.probs, g, ("1",) * len(g)),
            Stream("intent/goal", t, goal_idx, ("index",)),
            Stream("command/twist", t, self.twist, TWIST_COLUMNS, ("m/s",) * 3 + ("rad/s",) * 3, "world"),
            Stream("command/target", t, self.target, ("x", "y", "z"), ("m",) * 3, "world"),
            Stream("command/wrench", t, self.wrench, WRENCH_COLUMNS, WRENCH_UNITS, "world"),
            Stream("command/target_id", t, self.target_id, ("index",)),
        ]
        for name, arr in sorted(self.debug.items()):
            out.append(Stream(f"debug/{name}", t, arr, tuple(f"{name}[{i}]" for i in range(arr.shape[1]))))
        events = _changes(t, goal_idx, g, "intent_change", "goal") + _changes(
            t, self.target_id, g, "target_change", "target"
        )
        return out, events


def _changes(t: np.ndarray, idx: np.ndarray, goals: Sequence[str], kind: str, key: str) -> list[Event]:
    """An event wherever an index series changes (to a goal name, or '' for none)."""
    change = np.flatnonzero(np.diff(idx, prepend=-2.0) != 0)
    return [Event(int(t[i]), kind, {key: goals[int(idx[i])] if idx[i] >= 0 else ""}) for i in change]


def _context(log_meta: Mapping[str, Any], scenario: Mapping[str, Any], seed: int, dt: int) -> Context:
    return Context(scenario, dict(log_meta), np.random.default_rng(seed), dt)


def _step_loop(block: ObservationBlock, pipeline: Pipeline, rec: _Recorder) -> None:
    """The step-by-step path: at each tick, the latest sample of each stream seen so far.

    Its cost per tick is the engine's overhead on a user's controller, so the block is turned into
    Python lists once (rows as views, stamps as ints) and each tick only picks from them; from the
    tick where every stream has started, the same dict of rows is built without the checks."""
    names = list(block.values)
    rows = [list(block.values[n]) for n in names]
    stamps = [block.stamp_ns[n].tolist() for n in names]
    ticks = block.ticks.tolist()
    # the first tick at which every stream has a sample (stamps only grow along the ticks)
    started = max((next((i for i, s in enumerate(st) if s >= 0), len(ticks)) for st in stamps), default=0)
    step, put = pipeline.step, rec.put
    columns = list(zip(names, rows, stamps, strict=True))
    for i, t in enumerate(ticks):
        if i >= started:
            seen = {n: r[i] for n, r, _ in columns}
            at = {n: st[i] for n, _, st in columns}
        else:
            seen, at = {}, {}
            for n, r, st in columns:
                if st[i] >= 0:
                    seen[n], at[n] = r[i], st[i]
        intent, cmd = step(t, Observation(t, seen, at))
        put(i, intent, cmd)


def run_open_loop(
    log: Log,
    pipeline: Pipeline,
    rate_hz: float = 100.0,
    seed: int = 0,
    scenario: Mapping[str, Any] | None = None,
    vectorised: bool = True,
) -> Run:
    """Replay ``log`` through ``pipeline``: what would it have decided at every tick?

    A pipeline that offers ``batch(block, ctx)`` (a ``BatchPipeline``) is run on all ticks at once
    when ``vectorised``; the tests show it equals the step-by-step path.
    """
    dt = tick_ns(rate_hz)
    scenario = dict(scenario) if scenario is not None else scenario_from_log(log)
    ctx = _context(log.metadata, scenario, seed, dt)
    ticks = _ticks(log, pipeline.inputs, dt)
    pipeline.reset(ctx)
    block = observe_block(log, pipeline.inputs, ticks)
    goals = tuple(scenario.get("objects", {}))
    rec = _Recorder(ticks, goals)
    if vectorised and isinstance(pipeline, BatchPipeline):
        result = pipeline.batch(block, ctx)
        rec.probs[:], rec.twist[:], rec.target[:], rec.target_id[:] = (
            result.probs,
            result.twist,
            result.target,
            result.target_id,
        )
        if result.wrench is not None:
            rec.wrench[:] = result.wrench
        rec.debug = dict(result.debug)
    else:
        _step_loop(block, pipeline, rec)
    streams, events = rec.streams()
    config = RunConfig(pipeline.name, seed, rate_hz, "open", dict(pipeline.params))
    meta = {
        "log_id": log.metadata.get("log_id", ""),
        "pipeline": pipeline.name,
        "seed": seed,
        "rate_hz": rate_hz,
        "goals": list(goals),
        "mode": "open",
    }
    return Run(config, Log.from_streams(streams, events, metadata=meta), log)


# -- closed loop ---------------------------------------------------------------------------


StateT = TypeVar("StateT")  # a scenario's world state: a value (copyable), as in Waymax
ActionT = TypeVar("ActionT")  # what its human model does at a tick (hand motion, force, choices)


class World(Protocol[StateT, ActionT]):
    """A study's task: objects, robot, sensors, stepped explicitly (Gymnasium's way). Each scenario
    types its own state and human action, e.g. ``World[WorldState, HumanAction]``."""

    def reset(self, ctx: Context) -> StateT: ...

    def observe(self, state: StateT) -> Observation: ...

    def step(self, state: StateT, command: Command, human: ActionT, dt_ns: int) -> StateT: ...

    def done(self, state: StateT) -> bool: ...


class HumanModel(Protocol[ActionT]):
    """A synthetic participant: ``act`` gives the scenario's human action at each tick."""

    def reset(self, ctx: Context) -> None: ...

    def act(self, t_ns: int, obs: Observation) -> ActionT: ...


def closed_steps(
    world: World, human: HumanModel, pipeline: Pipeline, state: Any, dt: int, n_max: int
) -> tuple[dict[str, list[np.ndarray]], list[int], list[tuple[Intent, Command]], Any]:
    """At most ``n_max`` ticks of the closed loop from ``state``, in the fixed order observe, human,
    pipeline, step; stops at the tick where the world is done. Returns the observed rows by stream,
    the ticks (ns), the pipeline's (intent, command) per tick and the last state."""
    rows: dict[str, list[np.ndarray]] = {}
    ticks: list[int] = []
    intents: list[tuple[Intent, Command]] = []
    for _ in range(n_max):
        obs = world.observe(state)
        for name, v in obs.values.items():
            rows.setdefault(name, []).append(np.asarray(v, dtype=np.float64))
        ticks.append(obs.t_ns)
        action = human.act(obs.t_ns, obs)
        intent, cmd = pipeline.step(obs.t_ns, obs)
        intents.append((intent, cmd))
        if world.done(state):
            break
        state = world.step(state, cmd, action, dt)
    return rows, ticks, intents, state


def run_closed_loop(
    world: World,
    human: HumanModel,
    pipeline: Pipeline,
    scenario: Mapping[str, Any],
    rate_hz: float = 100.0,
    seed: int = 0,
    max_s: float = 30.0,
    metadata: Mapping[str, Any] | None = None,
) -> Run:
    """Step ``world`` with the human's actions and the pipeline's commands until it is done.

    One generator, seeded from ``seed``, is shared in a fixed order (world, human, pipeline
    reset; then per tick: observe, human, pipeline, step), so a run is reproducible. The
    world's observations, tick by tick, become the run's ``world`` log.
    """
    dt = tick_ns(rate_hz)
    meta = dict(metadata or {})
    ctx = _context(meta, scenario, seed, dt)
    state = world.reset(ctx)
    human.reset(ctx)
    pipeline.reset(ctx)
    goals = tuple(scenario.get("objects", {}))
    n_max = int(max_s * 1e9 // dt) + 1
    rows, ticks, intents, state = closed_steps(world, human, pipeline, state, dt, n_max)
    tk = np.asarray(ticks, dtype=np.int64)
    rec = _Recorder(tk, goals)
    for i, (intent, cmd) in enumerate(intents):
        rec.put(i, intent, cmd)
    streams, events = rec.streams()
    columns = getattr(world, "columns", {})
    world_streams = [
        Stream(
            name, tk[-len(r) :], np.stack(r), *columns.get(name, (tuple(f"v{i}" for i in range(len(r[0]))),))
        )
        for name, r in sorted(rows.items())
    ]
    world_events = list(getattr(world, "events", lambda s: [])(state))
    world_log = Log.from_streams(world_streams, world_events, metadata={**meta, "mode": "closed"})
    return closed_run(pipeline, seed, rate_hz, goals, meta, Log.from_streams(streams, events), world_log)


def closed_run(
    pipeline: Pipeline,
    seed: int,
    rate_hz: float,
    goals: Sequence[str],
    meta: Mapping[str, Any],
    outputs: Log,
    world_log: Log,
    extra: Mapping[str, Any] | None = None,
) -> Run:
    """A closed loop's ``Run``: its configuration, and its outputs with the run's metadata (the log
    it re-simulates, the pipeline, seed, rate, goals, ``mode`` "closed", and ``extra``)."""
    config = RunConfig(pipeline.name, seed, rate_hz, "closed", dict(pipeline.params))
    out_meta = {
        "log_id": meta.get("log_id", ""),
        "pipeline": pipeline.name,
        "seed": seed,
        "rate_hz": rate_hz,
        "goals": list(goals),
        "mode": "closed",
        **(extra or {}),
    }
    return Run(config, outputs.replace(metadata=out_meta), world_log)
