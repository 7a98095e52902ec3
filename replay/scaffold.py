"""``replay new pipeline NAME``: the skeleton of a pipeline of one's own, with a test beside it.

``NAME.py`` holds an intent model, a controller and the factory ``make`` that composes them (the
reaching task's nearest-object intent and a proportional controller: a working start to edit);
``test_NAME.py`` replays a small synthesised reaching log through it with
``replay.engine.run_open_loop`` and checks what the commands say. The written skeleton passes its
own test. Nothing is ever overwritten.
"""

from __future__ import annotations

import re
from pathlib import Path
from string import Template

_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")

PIPELINE = Template('''\
"""$name: a pipeline of one's own for hrc-replay (written by `replay new pipeline $name`).

An intent model (what is the person reaching for?) and a controller (what is the robot told?),
composed by ``make``, whose keyword arguments are the parameters (``-P gain=0.5``):

    replay run LOG -p $file:make -P gain=0.5 --out runs/$name
    replay compare --logs LOGS --pipelines $file:make,nearest-goal --out cmp-$name
    python -m pytest $test_file

Start from here: the intent below is "the object nearest the hand", the controller a
proportional law toward it. See docs/extending.md of hrc-replay.
"""

import numpy as np
from replay.pipelines import Command, Intent, Pipeline

# the streams the pipeline reads: x y z (m, world frame) qx qy qz qw
HAND, ROBOT = "hand/pose", "robot/ee_pose"


class MyIntent:
    """A belief over the objects: softmax of -(distance to the hand) / ``scale`` (m)."""

    def __init__(self, scale=0.05):
        self.scale = scale  # parameters in the constructor, state after reset

    def reset(self, ctx):
        objects = ctx.scenario["objects"]  # object id -> (x, y, z), m, world frame
        self.goals = tuple(objects)
        self.xyz = np.array([objects[g][:3] for g in self.goals], dtype=float)

    def update(self, t_ns, obs):
        hand = obs.get(HAND)  # None until the stream's first sample
        if hand is None:
            return Intent(self.goals)
        score = -np.linalg.norm(self.xyz - hand[:3], axis=1) / self.scale
        p = np.exp(score - score.max())
        return Intent(self.goals, p / p.sum())


class MyController:
    """Head for the likeliest goal: twist = gain * (goal - end effector), capped (m/s)."""

    def __init__(self, gain=1.0, max_speed=0.3):
        self.gain, self.max_speed = gain, max_speed

    def reset(self, ctx):
        self.objects = ctx.scenario["objects"]
        home = ctx.scenario.get("robot_home", (0.0, 0.45, 0.15))
        self.home = np.array(home, dtype=float)

    def command(self, t_ns, obs, intent):
        if intent.goal is None:
            return Command(mode="wait")
        ee = obs.get(ROBOT)  # a recorded log may have none: the robot is at home
        ee = self.home if ee is None else ee[:3]
        target = np.array(self.objects[intent.goal][:3], dtype=float)
        v = self.gain * (target - ee)
        speed = np.linalg.norm(v)
        if speed > self.max_speed:
            v = v * (self.max_speed / speed)
        return Command(np.concatenate([v, np.zeros(3)]), target, intent.goal, "reach")


def make(gain=1.0, scale=0.05, max_speed=0.3):
    """$name: nearest-object intent, proportional controller."""
    return Pipeline(
        "$pipeline",
        MyIntent(scale),
        MyController(gain, max_speed),
        inputs=(HAND, ROBOT),
        params={"gain": gain, "scale": scale, "max_speed": max_speed},
    )
''')

TEST = Template('''\
"""The test of $name.py (written by `replay new pipeline $name`): a synthesised
reaching trial replayed through the pipeline, open loop, step by step.

    python -m pytest $test_file
"""

from pathlib import Path

import numpy as np
import pytest
from replay.engine import run_open_loop
from replay.plugins import load_spec
from replay.scenarios import get_scenario

# the pipeline's file beside this one, loaded as `replay run -p $name.py:make` loads it
make = load_spec(f"{Path(__file__).with_name('$name.py')}:make")


@pytest.fixture(scope="module")
def log():
    return get_scenario("reaching").synthesize(participant=1, trial=1, seed=0)


def test_it_commands_every_tick_within_its_speed_limit(log):
    run = run_open_loop(log, make(max_speed=0.2), 100.0, seed=0, vectorised=False)
    twist = run.outputs["command/twist"].values
    assert len(twist) > 100 and np.isfinite(twist).all()
    assert np.linalg.norm(twist[:, :3], axis=1).max() <= 0.2 + 1e-9


def test_it_ends_heading_for_the_object_the_person_took(log):
    run = run_open_loop(log, make(), 100.0, seed=0, vectorised=False)
    taken = [e.data["object"] for e in log.events if e.kind == "trial_end"][-1]
    goals = run.outputs.metadata["goals"]
    target_id = run.outputs["command/target_id"].values[:, 0]
    assert goals[int(target_id[-1])] == taken
    # the commanded twist points from the robot's home toward the commanded target
    home = np.array(log.metadata["scenario_description"]["robot_home"])
    target = run.outputs["command/target"].values[-1]
    assert np.dot(run.outputs["command/twist"].values[-1, :3], target - home) > 0


def test_the_same_seed_gives_the_same_commands(log):
    a = run_open_loop(log, make(gain=0.5), 100.0, seed=3, vectorised=False)
    b = run_open_loop(log, make(gain=0.5), 100.0, seed=3, vectorised=False)
    twist = "command/twist"
    assert np.array_equal(a.outputs[twist].values, b.outputs[twist].values)
''')


def pipeline_files(name: str, out: str | Path = ".") -> dict[Path, str]:
    """The two files ``replay new pipeline NAME`` writes, by path: ``NAME.py`` and ``test_NAME.py``."""
    if not _NAME.match(name):
        raise ValueError(
            f"{name!r} is not a name for a pipeline file: letters, digits and _, not starting with a digit "
            "(it becomes NAME.py and test_NAME.py)"
        )
    folder = Path(out)
    module, test = folder / f"{name}.py", folder / f"test_{name}.py"
    fields = {
        "name": name,
        "pipeline": name.replace("_", "-"),
        "file": module.as_posix(),
        "test_file": test.as_posix(),
    }
    return {module: PIPELINE.substitute(fields), test: TEST.substitute(fields)}


def write_pipeline(name: str, out: str | Path = ".") -> list[Path]:
    """Write ``NAME.py`` and ``test_NAME.py`` into ``out`` (made if missing); an existing file of
    either name is an error and nothing is written."""
    files = pipeline_files(name, out)
    for path in files:
        if path.exists():
            raise ValueError(
                f"{path}: already exists; not overwritten (remove it, or pick another NAME or --out)"
            )
    Path(out).mkdir(parents=True, exist_ok=True)
    for path, text in files.items():
        with open(path, "x", encoding="utf-8") as fh:  # "x": never over a file made meanwhile
            fh.write(text)
    return list(files)


__all__ = ["pipeline_files", "write_pipeline"]
