"""The co-manipulation conflict-resolution study (issue #5): its study file."""

from pathlib import Path

from replay.study import StudyFile

comanipulation = StudyFile(Path(__file__).with_name("comanipulation.toml"))
