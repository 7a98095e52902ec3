"""The force-aware action-chunking policies of issue #8 as three named pipelines.

- ``act``: ACT (state, and images when the model has them; the force is not read);
- ``act-force``: ACT with a late-fused force branch;
- ``afc``: force as an encoder token, plus a force-prediction branch (its prediction is
  recorded as the debug array ``future_force``, 300 values: 50 frames × fx fy fz tx ty tz, N
  and N·m, world frame).

Baselines beside them (no training):

- ``ct-hold``: holds the grasp point where it is at each re-plan (every ``execute`` ticks, 10
  as the policies; ``execute=0`` holds the first position for the whole trial, a robot that
  does not help);
- ``ct-admittance``: the known-admittance predictor, on the policies' cadence: at each re-plan
  (every ``execute`` ticks, 10) it takes the position x0 and the causally filtered wrist force F0
  (``robot/wrench``), and k ticks on targets where the earlier pure-admittance demonstrator
  (``B_ADM`` 25 N·s/m) would have moved the grasp point under that force,
  ``x0 + (k + 1) dt F0_xy / B_ADM`` (``execute=1``: every tick from the current position);
- ``ct-teleop``: the demonstrator itself (``studies.cotransport.teleop``; it reads the person's
  target from ``truth/human_target``, so it is an oracle of the intent, delayed by
  ``latency_s``), for the demonstrations' closed loop and as the leading-partner reference.

``afc-ens`` is ``afc`` with temporal ensembling on (``ensemble=1``), a row of its own in the preset.

Parameters: ``model`` (a model file from ``replay train-policy``; required, and of the
pipeline's own model type), ``ensemble`` (0: predict a chunk, execute ``execute`` frames of it,
re-plan; 1: re-plan every tick and average, for the next frame, every chunk that covers it
with weights exp(−0.01 i), i = 0 the oldest, as ACT's temporal ensembling), ``execute``
(frames executed per chunk, default the model's own, 10 in the study).

Inputs ``robot/wrench`` (the wrist F/T sensor; the person's own wrench is never a policy input)
and ``robot/state`` (+ ``camera/top`` when the model uses images).
Each tick, at the model's 50 Hz: the latest wrench sample goes through the causal 10 Hz
Butterworth (``data.CausalFilter``, state per channel; training used the zero-phase filter on
whole logs, which a live robot cannot), into a history of the last ``force_window`` frames
(the first frame repeated until it fills); a chunk is predicted when due, and
``Command.target`` is the chunk's position for the next frame (t + 20 ms, m, world frame).
Until both streams have a sample the target is NaN (the robot's own admittance). Debug array
``plan``: the active chunk (the newest one when ensembling), chunk × x y z, m, world frame.

Inference runs on one torch thread under ``inference_mode``, so results do not depend on the
machine; a model file is read once per (path, size, modification time) and shared.
"""

from __future__ import annotations

from collections import deque
from pathlib import Path
from typing import Any

import numpy as np

from .base import Command, Context, Intent, Observation, Pipeline
from .registry import register

HUMAN, STATE, CAMERA = "robot/wrench", "robot/state", "camera/top"  # HUMAN: the force a policy reads
INPUTS = (HUMAN, STATE)
B_ADM = 25.0  # N·s/m: the earlier pure-admittance demonstrator's damping (world.B_ADM)
ENSEMBLE_K = 0.01  # ACT's temporal-ensembling rate: weight exp(−k i), i = 0 the oldest chunk
KINDS = {"act": "act", "act-force": "act_force", "afc": "afc"}

_POLICIES: dict[tuple, Any] = {}


def load_cached(path: str | Path, kind: str):
    """``load_policy(path, expect_model=kind)``, kept per (file, size, mtime, kind): a closed-loop
    sweep makes one pipeline per trial, and reading a model costs more than a tick."""
    from ..learn.act.model_file import load_policy

    p = Path(path)
    if not p.is_file():
        return load_policy(p, expect_model=kind)  # its own error
    st = p.stat()
    key = (str(p.resolve()), st.st_size, st.st_mtime_ns, kind)
    if key not in _POLICIES:
        if len(_POLICIES) >= 8:
            _POLICIES.clear()
        _POLICIES[key] = load_policy(p, expect_model=kind)
    return _POLICIES[key]


class NoBelief:
    """These policies keep no separate belief: the chunk is the controller's."""

    def reset(self, ctx: Context) -> None:
        self._intent = Intent()

    def update(self, t_ns: int, obs: Observation) -> Intent:
        return self._intent


def ensemble_weights(n: int) -> np.ndarray:
    """Temporal-ensembling weights of ``n`` predictions, oldest first, summing to 1."""
    w = np.exp(-ENSEMBLE_K * np.arange(n))
    return w / w.sum()


class ChunkController:
    """Predict a chunk of positions, execute ``execute`` frames of it, re-plan (or ensemble)."""

    def __init__(self, policy: Any, name: str, ensemble: bool, execute: int) -> None:
        self.policy, self.name, self.ensemble, self.execute = policy, name, bool(ensemble), int(execute)
        cfg = policy.cfg
        self.chunk, self.window = int(cfg.chunk), int(cfg.force_window)
        self.images = tuple(int(v) for v in cfg.image_shape) if cfg.image_encoder else None

    def reset(self, ctx: Context) -> None:
        from ..learn.act.data import CONTROL_HZ, CausalFilter

        rate = 1e9 / ctx.dt_ns
        if abs(rate - CONTROL_HZ) > 1e-6 * CONTROL_HZ:
            raise ValueError(
                f"{self.name}: the policy runs at its frame rate of {CONTROL_HZ:g} Hz; "
                f"the engine ticks at {rate:g} Hz (run at rate_hz={CONTROL_HZ:g}, "
                f"`replay run --rate {CONTROL_HZ:g}`)"
            )
        self.filter = CausalFilter(rate)
        self.hist: np.ndarray | None = None  # (window, 6) filtered force, last row = now
        self.tick = 0  # ticks since the first plan was possible
        self.active: np.ndarray | None = None  # (chunk, 3), m
        self.since = 0  # frames of the active chunk already executed
        self.future: np.ndarray | None = None
        self.chunks: deque[tuple[int, np.ndarray]] = deque(maxlen=self.chunk)
        self.last_pos: np.ndarray | None = None  # the position one tick ago, for the velocity

    def _push(self, f: np.ndarray) -> None:
        y = self.filter(f)
        if self.hist is None:
            self.hist = np.repeat(y[None], self.window, axis=0)
        else:
            self.hist = np.concatenate([self.hist[1:], y[None]])

    def _plan(self, state: np.ndarray, image: np.ndarray | None) -> None:
        pos, future = self.policy.predict_chunk(state, self.hist, image)  # on one torch thread
        self.active, self.future, self.since = pos, future, 0
        if self.ensemble:
            self.chunks.append((self.tick, pos))

    def command(self, t_ns: int, obs: Observation, intent: Intent) -> Command:
        v = obs.values
        f, s = v.get(HUMAN), v.get(STATE)
        if f is not None:
            self._push(np.asarray(f, dtype=np.float64))
        image = None
        if self.images is not None and v.get(CAMERA) is not None:
            image = np.asarray(v[CAMERA], dtype=np.float64).reshape(self.images)
        if s is None or self.hist is None or (self.images is not None and image is None):
            return Command()
        from ..learn.act.data import with_velocity

        s = np.asarray(s, dtype=np.float64)
        state = with_velocity(s[None], self.last_pos)[0]  # as the training frames: velocity over a tick
        self.last_pos = s[:3].copy()
        if self.ensemble or self.active is None or self.since >= self.execute:
            self._plan(state, image)
        if self.ensemble:
            preds = [c[self.tick - p] for p, c in self.chunks if self.tick - p < self.chunk]  # oldest first
            target = ensemble_weights(len(preds)) @ np.stack(preds)
        else:
            target = self.active[self.since].copy()
        self.since += 1
        self.tick += 1
        debug = {"plan": self.active.reshape(-1)}
        if self.future is not None:
            debug["future_force"] = self.future.reshape(-1)
        return Command(target=target, debug=debug)


class ChunkPipeline(Pipeline):
    """An action-chunking pipeline (step path only: re-planning depends on the past ticks)."""


def _make(name: str, model: str, ensemble: int, execute: int, label: str = "") -> ChunkPipeline:
    kind = KINDS[name]
    name = label or name
    if not model:
        raise ValueError(
            f"{name} needs model=PATH: a policy file of model type {kind!r} "
            f"(`replay train-policy --model {kind}` writes one)"
        )
    if int(ensemble) not in (0, 1):
        raise ValueError(
            f"{name}: ensemble is 0 (execute and re-plan) or 1 (temporal ensembling), not {ensemble}"
        )
    policy = load_cached(model, kind)
    chunk = int(policy.cfg.chunk)
    execute = int(execute) or int(policy.cfg.execute)
    if not 1 <= execute <= chunk:
        raise ValueError(f"{name}: execute must lie in 1..{chunk} (the model's chunk), not {execute}")
    inputs = INPUTS + ((CAMERA,) if policy.cfg.image_encoder else ())
    ctl = ChunkController(policy, name, bool(int(ensemble)), execute)
    params = {"model": str(model), "ensemble": int(ensemble), "execute": execute}
    return ChunkPipeline(name, NoBelief(), ctl, inputs, params)


@register("act", INPUTS, "co-transport: ACT action chunks (model=PATH; ensemble=0/1, execute=N)")
def act(model: str = "", ensemble: int = 0, execute: int = 0) -> ChunkPipeline:
    return _make("act", model, ensemble, execute)


@register(
    "act-force", INPUTS, "co-transport: ACT with a late-fused force branch (model=PATH; ensemble, execute)"
)
def act_force(model: str = "", ensemble: int = 0, execute: int = 0) -> ChunkPipeline:
    return _make("act-force", model, ensemble, execute)


@register(
    "afc", INPUTS, "co-transport: force-fused ACT with force prediction (model=PATH; ensemble, execute)"
)
def afc(model: str = "", ensemble: int = 0, execute: int = 0) -> ChunkPipeline:
    return _make("afc", model, ensemble, execute)


@register("afc-ens", INPUTS, "co-transport: AFC with temporal ensembling of its chunks (model=PATH; execute)")
def afc_ens(model: str = "", ensemble: int = 1, execute: int = 0) -> ChunkPipeline:
    return _make("afc", model, ensemble, execute, label="afc-ens")


class _Hold:
    """Target: the grasp point as it was at the last re-plan (every ``execute`` ticks; 0: the first)."""

    def __init__(self, execute: int) -> None:
        self.execute = int(execute)

    def reset(self, ctx: Context) -> None:
        self.held: np.ndarray | None = None
        self.since = 0

    def command(self, t_ns: int, obs: Observation, intent: Intent) -> Command:
        s = obs.values.get(STATE)
        if s is None:
            return Command()
        if self.held is None or (self.execute and self.since >= self.execute):
            self.held, self.since = np.asarray(s[:3], dtype=np.float64).copy(), 0
        self.since += 1
        return Command(target=self.held.copy())


@register(
    "ct-hold", (STATE,), "co-transport baseline: hold the position at each re-plan (execute=N, 0: always)"
)
def ct_hold(execute: int = 10) -> Pipeline:
    if int(execute) < 0:
        raise ValueError(f"ct-hold: execute is 0 (hold the first position) or a tick count, not {execute}")
    return Pipeline("ct-hold", NoBelief(), _Hold(int(execute)), (STATE,), {"execute": int(execute)})


class _Admittance:
    """Targets of the known admittance on the policies' cadence: at each re-plan (every
    ``execute`` ticks) the position x0 and the causally filtered wrist force F0 there; k ticks
    later the target is x0 + (k + 1) dt F0_xy / B_ADM, the admittance's motion under a held force."""

    def __init__(self, execute: int) -> None:
        self.execute = int(execute)

    def reset(self, ctx: Context) -> None:
        from ..learn.act.data import CausalFilter

        self.dt = ctx.dt_ns * 1e-9
        self.filter = CausalFilter(1e9 / ctx.dt_ns)
        self.x0: np.ndarray | None = None
        self.v0 = np.zeros(3)
        self.since = 0

    def command(self, t_ns: int, obs: Observation, intent: Intent) -> Command:
        f, s = obs.values.get(HUMAN), obs.values.get(STATE)
        if f is None or s is None:
            return Command()
        y = self.filter(np.asarray(f, dtype=np.float64))  # every tick, as the policies' filter
        if self.x0 is None or self.since >= self.execute:
            self.x0, self.since = np.asarray(s[:3], dtype=np.float64).copy(), 0
            self.v0 = np.array([y[0] / B_ADM, y[1] / B_ADM, 0.0])  # m/s
        self.since += 1
        return Command(target=self.x0 + self.since * self.dt * self.v0)


@register(
    "ct-admittance",
    INPUTS,
    "co-transport baseline: the known admittance applied to the filtered force (execute=N ticks per re-plan)",
)
def ct_admittance(execute: int = 10) -> Pipeline:
    if int(execute) < 1:
        raise ValueError(f"ct-admittance: execute is the ticks per re-plan, at least 1, not {execute}")
    return Pipeline("ct-admittance", NoBelief(), _Admittance(int(execute)), INPUTS, {"execute": int(execute)})


@register(
    "ct-teleop",
    (STATE, HUMAN, "robot/ee_pose", "truth/human_target"),
    "co-transport: the demonstrating teleoperator, an intent oracle (latency_s, speed_m_s, compliance)",
)
def ct_teleop(latency_s: float = 0.2, speed_m_s: float = 0.3, compliance: float = 10.0) -> Pipeline:
    from ..studies.cotransport.teleop import Teleoperator

    ctl = Teleoperator(float(latency_s), float(speed_m_s), float(compliance))
    params = {"latency_s": float(latency_s), "speed_m_s": float(speed_m_s), "compliance": float(compliance)}
    return Pipeline(
        "ct-teleop", NoBelief(), ctl, (STATE, HUMAN, "robot/ee_pose", "truth/human_target"), params
    )
