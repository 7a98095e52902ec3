"""The two protocols every pipeline is made of, and the values that pass between them.

An ``IntentModel`` turns observations into a belief about the human (``Intent``); a
``Controller`` turns observations and that belief into what the robot is told
(``Command``). Both follow scikit-learn's estimator idea: parameters in the constructor,
state only after ``reset``. A ``Pipeline`` names one of each and the streams it reads.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

# the defaults of Intent and Command, copied for each value: a copy of a small array costs a third
# of making one (np.full is slow), and a controller runs once a tick
_EMPTY = np.empty(0)
_ZEROS6 = np.zeros(6)
_NAN3 = np.full(3, np.nan)


@dataclass(frozen=True)
class Context:
    """What a pipeline may know before the first tick.

    ``scenario`` describes the task (object ids and positions in m, world frame...);
    ``metadata`` is the log's; ``rng`` is the run's seeded generator, the only randomness
    a pipeline may use; ``dt_ns`` is the engine's tick.
    """

    scenario: Mapping[str, Any]
    metadata: Mapping[str, Any]
    rng: np.random.Generator
    dt_ns: int


@dataclass(frozen=True)
class Observation:
    """The latest sample, at or before the tick, of each stream the pipeline asked for.

    ``values[name]`` is that sample's (C,) row, or absent while the stream has not started;
    ``stamp_ns[name]`` is the sample's own time (zero-order hold: it may be older than the tick).
    """

    t_ns: int
    values: Mapping[str, np.ndarray]
    stamp_ns: Mapping[str, int]

    def get(self, name: str) -> np.ndarray | None:
        return self.values.get(name)


@dataclass
class Intent:
    """A belief about the human: probabilities over named goals, and debug arrays to record."""

    goals: tuple[str, ...] = ()
    probs: np.ndarray = field(default_factory=_EMPTY.copy)
    debug: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def goal(self) -> str | None:
        """The most probable goal (the first of equals), or None without a belief."""
        if not len(self.probs) or not np.isfinite(self.probs).any():
            return None
        return self.goals[int(np.nanargmax(self.probs))]


@dataclass
class Command:
    """What the robot is told: an end-effector twist (vx vy vz wx wy wz, m/s and rad/s, world
    frame) and/or a target position (x y z, m, world frame), a mode, and debug arrays.

    ``wrench`` (fx fy fz tx ty tz, N and N·m, world frame) is the wrench the robot applies to a
    held object of its own accord (an attractive field, an extra damping), for controllers of
    physical interaction; zero otherwise."""

    twist: np.ndarray = field(default_factory=_ZEROS6.copy)
    target: np.ndarray = field(default_factory=_NAN3.copy)
    target_id: str = ""
    mode: str = ""
    debug: dict[str, np.ndarray] = field(default_factory=dict)
    wrench: np.ndarray = field(default_factory=_ZEROS6.copy)


@dataclass(frozen=True)
class ObservationBlock:
    """Every tick's observations at once, for pipelines with a vectorised path.

    ``ticks`` (T,) int64 ns; ``values[name]`` is (T, C) with NaN rows before the stream's first
    sample; ``stamp_ns[name]`` is (T,) with -1 there.
    """

    ticks: np.ndarray
    values: Mapping[str, np.ndarray]
    stamp_ns: Mapping[str, np.ndarray]


@dataclass
class CommandBlock:
    """Every tick's belief and command at once, from a vectorised path (T ticks, G goals).

    ``probs`` (T, G) over the scenario's goals; ``twist`` (T, 6) m/s and rad/s, world frame;
    ``target`` (T, 3) m, world frame, NaN for none; ``target_id`` (T,) the goal's index, -1 for
    none; ``wrench`` (T, 6) N and N·m, world frame, or None for zero; ``debug`` name -> (T, k).
    """

    probs: np.ndarray
    twist: np.ndarray
    target: np.ndarray
    target_id: np.ndarray
    wrench: np.ndarray | None = None
    debug: dict[str, np.ndarray] = field(default_factory=dict)


@runtime_checkable
class BatchPipeline(Protocol):
    """A pipeline that can compute its open-loop output for a whole log at once; a test must show
    that it equals the step-by-step path."""

    def batch(self, block: ObservationBlock, ctx: Context) -> CommandBlock: ...


@runtime_checkable
class IntentModel(Protocol):
    def reset(self, ctx: Context) -> None: ...

    def update(self, t_ns: int, obs: Observation) -> Intent: ...


@runtime_checkable
class Controller(Protocol):
    def reset(self, ctx: Context) -> None: ...

    def command(self, t_ns: int, obs: Observation, intent: Intent) -> Command: ...


@dataclass
class Pipeline:
    """A named pairing of an intent model and a controller, and the streams they read."""

    name: str
    intent: IntentModel
    controller: Controller
    #: the streams it reads; a registered factory may leave them to its registration (declared once)
    inputs: tuple[str, ...] = ()
    params: dict[str, Any] = field(default_factory=dict)

    def reset(self, ctx: Context) -> None:
        self.intent.reset(ctx)
        self.controller.reset(ctx)

    def step(self, t_ns: int, obs: Observation) -> tuple[Intent, Command]:
        intent = self.intent.update(t_ns, obs)
        return intent, self.controller.command(t_ns, obs, intent)
