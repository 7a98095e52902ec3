"""The co-manipulation robot of issue #5 as four named pipelines.

- ``comanip-ml``: haptic features (``replay.features.HapticFeatureExtractor``) classified by a
  trained model (``model``: a skops file from ``replay.learn.model_io.save_model``, e.g. a
  Random Forest), optionally voted (``vote``: the buffer length, 0 = off); the controller
  leads toward the estimated target and resolves conflicts (CD: yield and re-estimate; CP:
  yield and brake with a higher damping).
  With ``features="force"`` it deploys ``model_force`` instead, a model of the 15 force
  features (the study's 30 -> 15 reduction).
- ``comanip-rb``: the same with ``replay.learn.rules.RuleClassifier`` (``rules``: a JSON file
  written by ``RuleClassifier.save_json``, or a JSON/TOML table of its thresholds; the
  declared defaults otherwise); ``variant="thesis"`` takes the study's WH thresholds
  (``rules_thesis``: the thesis variant's trained file).
- ``comanip-unyielding``: the attractive field and no conflict resolution: toward the
  scenario's ``robot_target`` when it names one (training trials), else toward estimated
  targets, one after the other as the box reaches them.
- ``comanip-passive``: pure hand guidance (the admittance alone, no target).

The controller core, its modelling choice and its parameters are in ``admittance.py``. All four
read ``human/wrench``, ``object/pose`` and ``robot/wrench`` (the features need both wrenches;
a stream not started yet counts as zeros, a pose not yet seen as the scenario's start) and
command the box's twist, the robot's active wrench F_R, its target and mode, with debug
arrays ``pattern`` (index into PATTERNS after voting, -1 without a classifier),
``pattern_raw`` (before voting), ``features`` (the 30 features, classifier modes only) and
``damping`` ([b], N·s/m). ``batch`` computes the features and patterns of all ticks at once
and then runs the same controller code tick by tick; it equals the step path exactly.
"""

from __future__ import annotations

import inspect
import json
import math
import tomllib
from collections.abc import Callable
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np

from .admittance import DEFAULT_WORKSPACE, ConflictController, ControllerParams
from .base import Command, CommandBlock, Context, Intent, Observation, ObservationBlock, Pipeline
from .registry import register

HUMAN, ROBOT, POSE = "human/wrench", "robot/wrench", "object/pose"
INPUTS = (HUMAN, POSE, ROBOT)
DEFAULT_Z = 0.20  # m: the carrying height when the scenario does not give one
NAME_WITHIN_M = 0.05  # an estimated target takes a location's name this close to it
_ZEROS6 = np.zeros(6)
_NONE = np.array([-1.0])
_NONE.setflags(write=False)
_ZEROS6.setflags(write=False)


def _workspace(scenario: dict) -> tuple[tuple[float, float, float, float], float]:
    ws = scenario.get("workspace")
    if not ws:
        return DEFAULT_WORKSPACE, DEFAULT_Z
    return (*map(float, ws["x_m"]), *map(float, ws["y_m"])), float(ws.get("z_m", DEFAULT_Z))


def _start(scenario: dict, workspace: tuple[float, float, float, float]) -> tuple[float, float]:
    if "start" in scenario:
        return float(scenario["start"][0]), float(scenario["start"][1])
    return (workspace[0] + workspace[1]) / 2.0, (workspace[2] + workspace[3]) / 2.0


class PatternIntent:
    """Features and a classifier (and a voting buffer): the interaction pattern at each tick."""

    def __init__(self, predict_one: Callable, predict: Callable, vote: int = 0) -> None:
        self.predict_one, self.predict, self.vote = predict_one, predict, int(vote)
        if self.vote < 0:
            raise ValueError(f"vote is a buffer length (0 = off), not {vote}")

    def reset(self, ctx: Context) -> None:
        from ..features.haptic import HapticFeatureExtractor
        from ..learn.voting import VotingBuffer

        self.extractor = HapticFeatureExtractor(rate_hz=1e9 / ctx.dt_ns)
        self.voter = VotingBuffer(self.vote) if self.vote else None

    def update(self, t_ns: int, obs: Observation) -> Intent:
        v = obs.values
        x = self.extractor.update(v.get(HUMAN, _ZEROS6), v.get(ROBOT, _ZEROS6))
        raw = int(self.predict_one(x))
        pat = self.voter.push(raw) if self.voter is not None else raw
        both = np.array([float(pat), float(raw)])
        return Intent(debug={"pattern": both[:1], "pattern_raw": both[1:], "features": x})

    def block(self, f_h: np.ndarray, f_r: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(features (T, 30), raw (T,), voted (T,)) for zero-filled wrench blocks."""
        from ..learn.voting import vote_block

        self.extractor.reset()
        x = self.extractor.transform(f_h, f_r)
        raw = np.asarray(self.predict(x), dtype=np.int64).reshape(-1)
        pat = vote_block(raw, self.vote) if self.vote else raw
        return x, raw, pat


class NoIntent:
    """No classifier: the pattern is -1 at every tick (one Intent, never changed)."""

    def reset(self, ctx: Context) -> None:
        self._intent = Intent(debug={"pattern": _NONE, "pattern_raw": _NONE})

    def update(self, t_ns: int, obs: Observation) -> Intent:
        return self._intent


class ComanipController:
    """The ``Controller`` around ``ConflictController`` (see admittance.py)."""

    def __init__(
        self, params: ControllerParams, estimate: bool, resolve: bool, scenario_target: bool
    ) -> None:
        self.params, self.estimate, self.resolve = params, estimate, resolve
        self.scenario_target = scenario_target

    def reset(self, ctx: Context) -> None:
        sc = dict(ctx.scenario)
        self.workspace, self.z = _workspace(sc)
        self.start = _start(sc, self.workspace)
        objects = sc.get("objects", {}) or {}
        self.objects = {k: (float(v[0]), float(v[1])) for k, v in objects.items()}
        fixed = None
        if self.scenario_target and sc.get("robot_target"):
            name = sc["robot_target"]
            xyz = sc.get("robot_target_xyz") or objects.get(name)
            if xyz is None:
                raise ValueError(f"the scenario's robot_target {name!r} has no position")
            fixed = (float(xyz[0]), float(xyz[1]))
        self.core = ConflictController(
            self.params, ctx.dt_ns * 1e-9, self.estimate, self.resolve, self.workspace, fixed
        )
        self._target_key: tuple[float, float] | None = None
        self._target_arr = np.full(3, np.nan)
        self._target_id = ""

    def _target(self) -> tuple[np.ndarray, str]:
        """The current target as an array and a name, recomputed only when it changes."""
        tg = self.core.target
        if tg != self._target_key:
            self._target_key = tg
            if tg is None:
                self._target_arr, self._target_id = np.full(3, np.nan), ""
            else:
                self._target_arr = np.array([tg[0], tg[1], self.z])
                best, name = NAME_WITHIN_M, ""
                for k, (ox, oy) in self.objects.items():
                    d = math.hypot(ox - tg[0], oy - tg[1])
                    if d <= best:
                        best, name = d, k
                self._target_id = name
        return self._target_arr, self._target_id

    def tick(self, fhx: float, fhy: float, x: float, y: float, pattern: int) -> Command:
        core = self.core
        vx, vy, frx, fry = core.tick(fhx, fhy, x, y, pattern)
        target, tid = self._target()
        # one array, viewed as twist, wrench and damping (numpy's cost is per array)
        row = np.array([vx, vy, 0.0, 0.0, 0.0, 0.0, frx, fry, 0.0, 0.0, 0.0, 0.0, core.b])
        return Command(row[:6], target, tid, core.mode, {"damping": row[12:]}, row[6:12])

    def command(self, t_ns: int, obs: Observation, intent: Intent) -> Command:
        v = obs.values
        fh, pose = v.get(HUMAN), v.get(POSE)
        fhx, fhy = (float(fh[0]), float(fh[1])) if fh is not None else (0.0, 0.0)
        x, y = (float(pose[0]), float(pose[1])) if pose is not None else self.start
        return self.tick(fhx, fhy, x, y, int(intent.debug["pattern"][0]))


class ComanipPipeline(Pipeline):
    """A co-manipulation pipeline with a vectorised open-loop path equal to the step path."""

    def batch(self, block: ObservationBlock, ctx: Context) -> CommandBlock:
        n = len(block.ticks)
        fh = np.nan_to_num(block.values[HUMAN], nan=0.0) if HUMAN in block.values else np.zeros((n, 6))
        fr = np.nan_to_num(block.values[ROBOT], nan=0.0) if ROBOT in block.values else np.zeros((n, 6))
        ctl: ComanipController = self.controller
        self.reset(ctx)
        debug: dict[str, np.ndarray] = {}
        if isinstance(self.intent, PatternIntent):
            feats, raw, pat = self.intent.block(fh, fr)
            debug["features"] = feats
        else:
            raw = pat = np.full(n, -1, dtype=np.int64)
        if POSE in block.values:
            pose = block.values[POSE][:, :2].copy()
            unseen = block.stamp_ns[POSE] < 0
            pose[unseen] = ctl.start
        else:
            pose = np.tile(ctl.start, (n, 1))
        twist, wrench = np.zeros((n, 6)), np.zeros((n, 6))
        goals = tuple(ctx.scenario.get("objects", {}))
        core, target_of = ctl.core, ctl._target
        fx, fy, px, py = fh[:, 0].tolist(), fh[:, 1].tolist(), pose[:, 0].tolist(), pose[:, 1].tolist()
        patterns = pat.tolist()
        rows, damping, targets, names = [], [], [], []
        for i in range(n):  # the same calls as the step path, tick by tick
            rows.append(core.tick(fx[i], fy[i], px[i], py[i], patterns[i]))
            damping.append(core.b)
            tg, tid = target_of()
            targets.append(tg)
            names.append(tid)
        index = {g: float(k) for k, g in enumerate(goals)}
        target_id = np.array([index.get(t, -1.0) for t in names]) if n else np.full(0, -1.0)
        target = np.array(targets) if n else np.full((0, 3), np.nan)
        out = np.array(rows) if rows else np.zeros((0, 4))
        twist[:, :2], wrench[:, :2] = out[:, :2], out[:, 2:]
        damping = np.array(damping)
        debug.update(
            pattern=pat.astype(np.float64)[:, None],
            pattern_raw=raw.astype(np.float64)[:, None],
            damping=damping[:, None],
        )
        return CommandBlock(np.full((n, len(goals)), np.nan), twist, target, target_id, wrench, debug)


# -- the registered pipelines ---------------------------------------------------------------

_CONTROLLER_PARAMS = tuple(f.name for f in fields(ControllerParams))


def _with_controller_params(factory: Callable) -> Callable:
    """Give ``factory(**own, **controller)`` a signature listing every ControllerParams field,
    so that the registry shows them and ``make_pipeline`` accepts them."""
    own = [p for p in inspect.signature(factory).parameters.values() if p.kind != p.VAR_KEYWORD]
    extra = [
        inspect.Parameter(f.name, inspect.Parameter.KEYWORD_ONLY, default=f.default, annotation=float)
        for f in fields(ControllerParams)
    ]
    factory.__signature__ = inspect.Signature(own + extra)
    return factory


def _make(
    name: str, intent: Any, estimate: bool, resolve: bool, scenario_target: bool, params: dict[str, Any], kw
) -> ComanipPipeline:
    bad = sorted(set(kw) - set(_CONTROLLER_PARAMS))
    if bad:
        raise TypeError(f"{name}: unknown parameter {bad[0]!r}")
    cp = ControllerParams(**{k: float(v) for k, v in kw.items()})
    ctl = ComanipController(cp, estimate, resolve, scenario_target)
    # the streams it reads are declared once, where it is registered
    return ComanipPipeline(
        name, intent, ctl, params={**params, **{k: getattr(cp, k) for k in _CONTROLLER_PARAMS}}
    )


_MODELS: dict[tuple, Any] = {}


def _load_model(path: str):
    """``load_model(path)``, kept per file (path, size, modification time): a closed-loop sweep
    makes one pipeline per trial, and reading a forest takes longer than simulating a trial.
    A bundle is only read from (predict, predict_one), so runs can share it."""
    from ..learn.model_io import load_model

    p = Path(path)
    if not p.is_file():
        return load_model(p)  # its own error
    st = p.stat()
    key = (str(p.resolve()), st.st_size, st.st_mtime_ns)
    if key not in _MODELS:
        if len(_MODELS) >= 8:
            _MODELS.clear()
        _MODELS[key] = load_model(p)
    return _MODELS[key]


def load_rules(path: str):
    """A RuleClassifier from a file: ``RuleClassifier.save_json``'s JSON, or a JSON/TOML table
    of thresholds (``negotiation_wh``, ``team_wh``, ``negotiation_cd``); defaults for ""."""
    from ..learn.rules import RuleClassifier

    if not path:
        return RuleClassifier()
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such rules file")
    if p.suffix.lower() == ".toml":
        d = tomllib.loads(p.read_text())
    else:
        try:
            d = json.loads(p.read_text())
        except ValueError as exc:
            raise ValueError(f"{p}: not JSON ({exc})") from None
    if d.get("kind") == "RuleClassifier":
        return RuleClassifier.from_json(d)
    d = d.get("thresholds", d)
    try:
        return RuleClassifier(**d)
    except TypeError as exc:
        raise ValueError(f"{p}: not a table of rule thresholds ({exc})") from None


#: which trained model comanip-ml deploys: the 30 features, or the 15 force features (30 -> 15)
ML_FEATURES = ("all", "force")
#: which rule set comanip-rb uses (replay.learn.rules.VARIANTS)
RB_VARIANTS = ("fitted", "thesis")


@register(
    "comanip-ml",
    INPUTS,
    "co-manipulation: a trained model (model=PATH, or model_force=PATH with features=force) "
    "classifies WH/CD/CP; resolves conflicts",
)
@_with_controller_params
def comanip_ml(
    model: str = "", vote: int = 0, features: str = "all", model_force: str = "", **controller: float
) -> ComanipPipeline:
    """``features="all"`` deploys ``model`` (trained on the 30 features), ``features="force"``
    deploys ``model_force`` (trained on the 15 force features: the study's 30 -> 15 reduction);
    the training step passes both paths, the study file picks one."""
    if features not in ML_FEATURES:
        raise ValueError(f"comanip-ml: features must be one of {', '.join(ML_FEATURES)}, not {features!r}")
    path = model if features == "all" else model_force
    if not path:
        need = "model=PATH" if features == "all" else "model_force=PATH (with features=force)"
        raise ValueError(
            f"comanip-ml needs {need}: a model file saved by replay.learn.model_io.save_model "
            "(replay train writes one)"
        )
    bundle = _load_model(path)
    if features == "force":
        from ..features.haptic import FORCE_FEATURE_NAMES

        if tuple(bundle.feature_names) != tuple(FORCE_FEATURE_NAMES):
            raise ValueError(f"comanip-ml: {path} does not take the 15 force features (features=force)")
    intent = PatternIntent(bundle.predict_one, bundle.predict, vote)
    own = {"model": str(model), "vote": int(vote), "features": features, "model_force": str(model_force)}
    return _make("comanip-ml", intent, True, True, False, own, controller)


@register(
    "comanip-rb",
    INPUTS,
    "co-manipulation: threshold rules (variant=fitted|thesis; rules=FILE / rules_thesis=FILE, "
    "optional) classify WH/CD/CP; resolves conflicts",
)
@_with_controller_params
def comanip_rb(
    rules: str = "", vote: int = 0, variant: str = "fitted", rules_thesis: str = "", **controller: float
) -> ComanipPipeline:
    """``variant="fitted"``: the rules of ``rules`` (all thresholds derived in training);
    ``variant="thesis"``: those of ``rules_thesis`` (the study's WH thresholds 0.90/0.95, CD/CP
    derived), or, with no file, the thesis variant's declared thresholds."""
    from ..learn.rules import RuleClassifier

    if variant not in RB_VARIANTS:
        raise ValueError(f"comanip-rb: variant must be one of {', '.join(RB_VARIANTS)}, not {variant!r}")
    if variant == "fitted":
        clf = load_rules(rules)
    else:
        clf = load_rules(rules_thesis) if rules_thesis else RuleClassifier(variant="thesis")
        if clf.variant != "thesis":
            raise ValueError(f"comanip-rb: {rules_thesis} holds {clf.variant!r} rules, not the thesis's")
    intent = PatternIntent(clf.predict_one, clf.predict, vote)
    own = {"rules": str(rules), "vote": int(vote), "variant": variant, "rules_thesis": str(rules_thesis)}
    return _make("comanip-rb", intent, True, True, False, own, controller)


@register(
    "comanip-unyielding",
    INPUTS,
    "co-manipulation: attractive field toward its target, no conflict resolution",
)
@_with_controller_params
def comanip_unyielding(**controller: float) -> ComanipPipeline:
    return _make("comanip-unyielding", NoIntent(), True, False, True, {}, controller)


@register("comanip-passive", INPUTS, "co-manipulation: pure hand guidance (the admittance alone)")
@_with_controller_params
def comanip_passive(**controller: float) -> ComanipPipeline:
    return _make("comanip-passive", NoIntent(), False, False, False, {}, controller)
