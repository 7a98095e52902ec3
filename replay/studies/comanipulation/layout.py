"""The co-manipulation study's layout: parking locations, the robot's workspace, the scenarios.

Everything comes from the package's layout file ``layout.toml`` (beside this module) (we chose
its coordinates: the study's text gives none). The scenarios are ours too, in the form issue #5
records: the thesis's Tables 4.1 and 4.4 are not available to us. Frame: the UR5 base frame,
x toward the human, y to the robot's left, z up (m); each position is the box centre.

Training trials (Tr-S1..Tr-S16) start at S; the robot (unyielding) heads for ``robot`` while
the human is shown ``human`` in order: the initial target, and perhaps a final one that
appears when the box comes within the switch radius of the initial one. Testing trials
(Ts-S1..Ts-S5) are four sub-tasks each, each a list of displayed targets (see
``switch_radius``); a sub-task ends after ``hold_s`` inside its final target's parking zone.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from functools import cache
from importlib import resources
from typing import Any

PATTERNS = ("WH", "CD", "CP")
N_TRAINING_TRIALS = 32  # Tr-S1..Tr-S16, twice
N_TESTING_TRIALS = 10  # Ts-S1..Ts-S5, twice


@dataclass(frozen=True)
class Scenario:
    """One scenario: its id, the phase, the robot's target (training only), the sub-tasks."""

    id: str
    phase: str  # "training" or "testing"
    subtasks: tuple[tuple[str, ...], ...]
    robot: str = ""  # the training robot's target
    patterns: tuple[str, ...] = ()  # the expected ground truth, in order (training)
    summary: str = ""


@dataclass(frozen=True)
class Layout:
    box_size_m: tuple[float, float, float]
    box_mass_kg: float
    z_m: float
    handle_offset_m: float
    handle_height_m: float
    workspace: tuple[float, float, float, float]  # x_min, x_max, y_min, y_max (m)
    parking_radius_m: float
    hold_s: float
    switch_radius_m: float
    switch_radius_before_intermediate_m: float
    time_limit_s: dict[str, float]
    locations: dict[str, dict[str, tuple[float, float, float]]]  # phase -> name -> xyz
    scenarios: dict[str, Scenario]

    def switch_radius(self, next_target: str) -> float:
        """How close the box comes to a displayed target before it vanishes and ``next_target``
        appears: 30 cm when the next one is an intermediate target (``X_1``), else 10 cm."""
        if is_intermediate(next_target):
            return self.switch_radius_before_intermediate_m
        return self.switch_radius_m

    def description(self, scenario: Scenario) -> dict[str, Any]:
        """The scenario description logs carry (plain data, positions in m)."""
        locs = self.locations[scenario.phase]
        x0, x1, y0, y1 = self.workspace
        out: dict[str, Any] = {
            "scenario_id": scenario.id,
            "phase": scenario.phase,
            "objects": {k: list(v) for k, v in sorted(locs.items())},
            "start": list(locs["S"]),
            "workspace": {"x_m": [x0, x1], "y_m": [y0, y1], "z_m": self.z_m},
            "subtasks": [list(s) for s in scenario.subtasks],
            "parking_radius_m": self.parking_radius_m,
            "hold_s": self.hold_s,
            "switch_radius_m": self.switch_radius_m,
            "switch_radius_before_intermediate_m": self.switch_radius_before_intermediate_m,
            "time_limit_s": self.time_limit_s[scenario.phase],
            "box": {
                "size_m": list(self.box_size_m),
                "mass_kg": self.box_mass_kg,
                "handle_offset_m": self.handle_offset_m,
                "handle_height_m": self.handle_height_m,
            },
            "layout_note": "coordinates chosen by us (the study gives none), UR5 base frame",
        }
        if scenario.robot:
            out["robot_target"] = scenario.robot
            out["robot_target_xyz"] = list(locs[scenario.robot])
        if scenario.patterns:
            out["expected_patterns"] = list(scenario.patterns)
        return out


def is_intermediate(name: str) -> bool:
    return name.endswith("_1")


@cache
def load_layout() -> Layout:
    """The study's layout, read once from the package's layout file."""
    text = resources.files("replay.studies.comanipulation").joinpath("layout.toml").read_text()
    d = tomllib.loads(text)
    locations = {
        phase: {k: tuple(float(c) for c in v) for k, v in d[phase]["locations"].items()}
        for phase in ("training", "testing")
    }
    scenarios: dict[str, Scenario] = {}
    for sid, s in d["training"]["scenarios"].items():
        scenarios[sid] = Scenario(
            sid, "training", (tuple(s["human"]),), s["robot"], tuple(s["patterns"]), s.get("summary", "")
        )
    for sid, s in d["testing"]["scenarios"].items():
        scenarios[sid] = Scenario(
            sid, "testing", tuple(tuple(st) for st in s["subtasks"]), "", (), s.get("summary", "")
        )
    for s in scenarios.values():
        names = [n for st in s.subtasks for n in st] + ([s.robot] if s.robot else [])
        unknown = sorted(set(names) - set(locations[s.phase]))
        if unknown:
            raise ValueError(f"layout file: scenario {s.id} names unknown location {unknown[0]!r}")
    box, ws, trial = d["box"], d["workspace"], d["trial"]
    return Layout(
        box_size_m=tuple(box["size_m"]),
        box_mass_kg=float(box["mass_kg"]),
        z_m=float(box["z_m"]),
        handle_offset_m=float(box["handle_offset_m"]),
        handle_height_m=float(box["handle_height_m"]),
        workspace=(*map(float, ws["x_m"]), *map(float, ws["y_m"])),
        parking_radius_m=float(trial["parking_radius_m"]),
        hold_s=float(trial["hold_s"]),
        switch_radius_m=float(trial["switch_radius_m"]),
        switch_radius_before_intermediate_m=float(trial["switch_radius_before_intermediate_m"]),
        time_limit_s={
            "training": float(trial["time_limit_training_s"]),
            "testing": float(trial["time_limit_testing_s"]),
        },
        locations=locations,
        scenarios=scenarios,
    )


def scenario_for_trial(phase: str, trial: int) -> Scenario:
    """Training trial 1..32 is Tr-S((t-1) % 16 + 1); testing trial 1..10 is Ts-S((t-1) % 5 + 1)."""
    n, prefix, count = (
        (N_TRAINING_TRIALS, "Tr-S", 16) if phase == "training" else (N_TESTING_TRIALS, "Ts-S", 5)
    )
    if not 1 <= trial <= n:
        raise ValueError(f"a {phase} trial is numbered 1..{n}, not {trial}")
    return load_layout().scenarios[f"{prefix}{(trial - 1) % count + 1}"]
