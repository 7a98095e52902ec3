"""The assembly study with precedence constraints (issue #7): its study file."""

from pathlib import Path

from replay.study import StudyFile

assembly = StudyFile(Path(__file__).with_name("assembly.toml"))
