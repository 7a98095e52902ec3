"""The force-aware action-chunking policies of issue #8 as three named pipelines.

- ``act``: ACT (state, and images when the model has them; the force is not read);
- ``act-force``: ACT with a late-fused force branch;
- ``afc``: force as an encoder token, plus a force-prediction branch (its prediction is
  recorded as the debug array ``future_force``, 300 values: 50 frames × fx fy fz tx ty tz, N
  and N·m, world frame).

Parameters: ``model`` (a model file from ``replay train-policy``; required, and of the
pipeline's own model type), ``ensemble`` (0: predict a chunk, execute ``execute`` frames of it,
re-plan; 1: re-plan every tick and average, for the next frame, every chunk that covers it
with weights exp(−0.01 i), i = 0 the oldest, as ACT's temporal ensembling), ``execute``
(frames executed per chunk, default the model's own, 10 in the study).

Inputs ``human/wrench`` and ``robot/state`` (+ ``camera/top`` when the model uses images).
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

HUMAN, STATE, CAMERA = "human/wrench", "robot/state", "camera/top"
INPUTS = (HUMAN, STATE)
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
        if self.ensemble or self.active is None or self.since >= self.execute:
            self._plan(np.asarray(s, dtype=np.float64), image)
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


def _make(name: str, model: str, ensemble: int, execute: int) -> ChunkPipeline:
    kind = KINDS[name]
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
