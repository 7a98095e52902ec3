"""The force-aware action-chunking co-transport study (issue #8): its study file."""

from pathlib import Path

from replay.study import StudyFile

cotransport = StudyFile(Path(__file__).with_name("cotransport.toml"))
