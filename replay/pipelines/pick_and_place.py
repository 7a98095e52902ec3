"""``dnf-anticipatory`` and ``dnf-non-anticipatory``: the pick-and-place study's robot (issue #6).

Intent: the four fields of ``replay.pipelines.dnf`` driven by the hand (AOL) and by which objects
are still on the table (ORL); the ASL's supra-threshold activation, per object, is the belief
(``Intent.probs``; NaN while the ASL has no peak). The four activations are recorded as debug
arrays ``debug/aol``, ``debug/orl``, ``debug/asl``, ``debug/ael`` (100 samples each, one row per tick).

Controller: the robot's target is the AEL's (``dnf.target_object``). It reaches for it, and once
its gripper holds an object (``robot/gripper`` = 1) carries it to the container. Both conditions
share the reactive fallback: when the target is taken from the table by the person first, the
robot retreats toward its home for ``retreat_s`` and then takes the AEL's new target. The
non-anticipatory condition differs only in the missing ASL → AEL coupling.

When is an object "taken" (for the ORL's input and for the fallback)? ``fallback="grasp"`` (the
``paper`` preset's default, as the paper triggers the fallback): as soon as an agent grasps it,
read from the world's ``objects/taken`` (1 per object once grasped or placed; a VR system knows
the grasp from the controller). Without that stream, and with ``fallback="moved"`` (the
``reference-code`` preset's default, our earlier behaviour), an object is on the table while its
pose (``objects/<id>/pose``) is within ``PRESENT_M`` of where the scenario places it, so the
robot notices a grasp only once the object has been carried 3 cm. The field position of an
object is p = (y + 0.25) / 0.5 · 50 cm, its y (m) along the line of objects.
"""

from __future__ import annotations

import numpy as np

from . import dnf
from .base import Command, Context, Intent, Observation, Pipeline
from .registry import register

HAND, ROBOT, GRIPPER, TAKEN = "hand/pose", "robot/ee_pose", "robot/gripper", "objects/taken"
OBJECT_IDS = ("A", "B", "C")
INPUTS = (HAND, ROBOT, GRIPPER, TAKEN, *(f"objects/{o}/pose" for o in OBJECT_IDS))
FALLBACKS = ("grasp", "moved")
#: each parameter preset's fallback trigger (``fallback=""`` picks it)
PRESET_FALLBACK = {"paper": "grasp", "reference-code": "moved"}
PRESENT_M = 0.03
DEFAULT_HOME = (0.35, 0.0, 0.25)
DEFAULT_CONTAINER = (0.0, 0.35, 0.08)


def field_position_cm(y: np.ndarray) -> np.ndarray:
    return (np.asarray(y, dtype=np.float64) + 0.25) / 0.5 * dnf.LENGTH_CM


def on_table(obs: Observation, goals: tuple[str, ...], homes: np.ndarray, fallback: str) -> np.ndarray:
    """(G,) bool: which objects are still on the table. ``grasp``: not yet grasped (the world's
    ``objects/taken``, its columns in ``goals`` order), falling back to ``moved`` where the
    observation lacks it; ``moved``: within ``PRESENT_M`` (m) of the object's home."""
    if fallback == "grasp":
        taken = obs.get(TAKEN)
        if taken is not None and len(taken) == len(goals):
            return np.asarray(taken, dtype=np.float64) < 0.5
    out = np.ones(len(goals), dtype=bool)
    for i, g in enumerate(goals):
        pose = obs.get(f"objects/{g}/pose")
        if pose is not None:
            out[i] = np.linalg.norm(pose[:3] - homes[i]) < PRESENT_M
    return out


def resolve_fallback(preset: str, fallback: str) -> str:
    fb = fallback or PRESET_FALLBACK.get(preset, "moved")
    if fb not in FALLBACKS:
        raise ValueError(f"unknown fallback {fallback!r}; known: {', '.join(FALLBACKS)}")
    return fb


class DnfIntent:
    """The four fields, stepped ``dt_ms`` at a time to the tick's log time."""

    def __init__(
        self, preset: str = "paper", anticipatory: bool = True, dt_ms: float = 20.0, fallback: str = ""
    ) -> None:
        if preset not in dnf.PRESETS:
            raise ValueError(f"unknown DNF preset {preset!r}; known: {', '.join(dnf.PRESETS)}")
        self.preset, self.anticipatory, self.dt_ms = preset, anticipatory, dt_ms
        self.fallback = resolve_fallback(preset, fallback)

    def reset(self, ctx: Context) -> None:
        objs = ctx.scenario.get("objects", {})
        if not objs:
            raise ValueError("the scenario names no objects")
        self.goals = tuple(objs)
        self.home_xyz = np.array([objs[g][:3] for g in self.goals], dtype=np.float64)
        self.slots = field_position_cm(self.home_xyz[:, 1])
        self.line_x = float(self.home_xyz[:, 0].mean())
        self.table_z = float(self.home_xyz[:, 2].mean())
        self.params = dnf.PRESETS[self.preset]
        seed = int(ctx.rng.integers(2**31))
        self.arch = dnf.Architecture(self.params, (seed,), self.anticipatory, self.dt_ms)
        self.state = self.arch.reset()
        self.t_ns: int | None = None
        self.target = -1

    def present(self, obs: Observation) -> np.ndarray:
        return on_table(obs, self.goals, self.home_xyz, self.fallback)

    def update(self, t_ns: int, obs: Observation) -> Intent:
        hand = obs.get(HAND)
        stim = np.zeros((1, len(dnf.FIELDS), dnf.N_SAMPLES))
        if hand is not None:
            stim[0, 0] = dnf.hand_stimulus(
                hand[:3], self.line_x, self.table_z, self.params.hand_sigma, self.params
            )
        stim[0, 1] = dnf.object_stimulus(self.present(obs), self.slots, self.params)
        n = 1 if self.t_ns is None else int(round((t_ns - self.t_ns) / 1e6 / self.dt_ms))
        self.t_ns = t_ns if self.t_ns is None else self.t_ns + int(round(n * self.dt_ms * 1e6))
        for _ in range(n):
            self.state = self.arch.step(self.state, stim)
        u = self.state.u[0]
        out = self.arch.output(self.state)[0]
        probs = dnf.inferred_object(u[2], out[2], self.slots)
        self.target = int(dnf.target_object(u[3], self.slots, self.params.target_threshold))
        debug = {name: u[i].copy() for i, name in enumerate(dnf.FIELDS)}
        debug["ael_target"] = np.array([float(self.target)])
        return Intent(self.goals, probs, debug)


class DnfController:
    """Reach for the AEL's target, carry to the container, retreat when the person took it first."""

    def __init__(
        self, max_speed: float = 0.5, gain: float = 4.0, retreat_s: float = 0.5, fallback: str = "moved"
    ) -> None:
        self.max_speed, self.gain, self.retreat_s = max_speed, gain, retreat_s
        self.fallback = resolve_fallback("", fallback)

    def reset(self, ctx: Context) -> None:
        objs = ctx.scenario.get("objects", {})
        self.goals = tuple(objs)
        self.objects = np.array([objs[g][:3] for g in self.goals], dtype=np.float64)
        self.home = np.array(ctx.scenario.get("robot_home", DEFAULT_HOME), dtype=np.float64)
        self.container = np.array(ctx.scenario.get("container", DEFAULT_CONTAINER), dtype=np.float64)
        self.current = -1  # the object the robot is going for
        self.retreat_until = -1

    def _twist(self, target: np.ndarray, ee: np.ndarray) -> np.ndarray:
        v = self.gain * (target - ee)
        speed = float(np.linalg.norm(v))
        if speed > self.max_speed:
            v = v * (self.max_speed / speed)
        return np.concatenate([v, np.zeros(3)])

    def command(self, t_ns: int, obs: Observation, intent: Intent) -> Command:
        ee_pose = obs.get(ROBOT)
        ee = self.home if ee_pose is None else ee_pose[:3]
        grip = obs.get(GRIPPER)
        holding = grip is not None and grip[0] > 0.5
        ael = int(np.asarray(intent.debug.get("ael_target", [-1.0]))[0])
        present = on_table(obs, self.goals, self.objects, self.fallback)
        if holding:
            self.current = -1
            return Command(self._twist(self.container, ee), self.container.copy(), "", "carry")
        if self.current >= 0 and not present[self.current]:
            # the reactive fallback: the person took it first
            self.current = -1
            self.retreat_until = t_ns + int(self.retreat_s * 1e9)
        if t_ns < self.retreat_until:
            return Command(self._twist(self.home, ee), self.home.copy(), "", "retreat")
        if ael >= 0 and present[ael]:
            self.current = ael
        elif self.current >= 0 and ael != self.current:
            self.current = -1
        if self.current < 0:
            return Command(self._twist(self.home, ee), self.home.copy(), "", "wait")
        target = self.objects[self.current]
        return Command(self._twist(target, ee), target.copy(), self.goals[self.current], "reach")


def _pipeline(
    name: str,
    anticipatory: bool,
    preset: str,
    dt_ms: float,
    max_speed: float,
    retreat_s: float,
    fallback: str,
):
    fb = resolve_fallback(preset, fallback)
    params = {
        "preset": preset,
        "dt_ms": dt_ms,
        "max_speed": max_speed,
        "retreat_s": retreat_s,
        "fallback": fb,
    }
    return Pipeline(
        name,
        DnfIntent(preset, anticipatory, dt_ms, fb),
        DnfController(max_speed, retreat_s=retreat_s, fallback=fb),
        params=params,  # the streams it reads: declared once, where it is registered
    )


@register(
    "dnf-anticipatory", INPUTS, "four coupled neural fields; the robot avoids the object the person goes for"
)
def dnf_anticipatory(
    preset: str = "paper",
    dt_ms: float = 20.0,
    max_speed: float = 0.5,
    retreat_s: float = 0.5,
    fallback: str = "",
) -> Pipeline:
    """``fallback``: "grasp" or "moved" (see the module docstring); "" takes the preset's."""
    return _pipeline("dnf-anticipatory", True, preset, dt_ms, max_speed, retreat_s, fallback)


@register(
    "dnf-non-anticipatory",
    INPUTS,
    "the same fields without the ASL -> AEL coupling: the robot reacts only once an object is gone",
)
def dnf_non_anticipatory(
    preset: str = "paper",
    dt_ms: float = 20.0,
    max_speed: float = 0.5,
    retreat_s: float = 0.5,
    fallback: str = "",
) -> Pipeline:
    """``fallback``: "grasp" or "moved" (see the module docstring); "" takes the preset's."""
    return _pipeline("dnf-non-anticipatory", False, preset, dt_ms, max_speed, retreat_s, fallback)
