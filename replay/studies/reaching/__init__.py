"""The generic baselines on synthetic reaching trials: open- and closed-loop study files."""

from pathlib import Path

from replay.study import StudyFile

baselines = StudyFile(Path(__file__).with_name("reaching-baselines.toml"))
baselines_closed = StudyFile(Path(__file__).with_name("reaching-baselines-closed.toml"))
