"""The anticipatory pick-and-place study (issue #6): its study file."""

from pathlib import Path

from replay.study import StudyFile

pick_and_place = StudyFile(Path(__file__).with_name("pick-and-place.toml"))
