"""Errors that readers raise: each names the file, the place in it and the problem."""

from __future__ import annotations

from pathlib import Path


class LogReadError(Exception):
    """A log could not be read.

    ``place`` says where, in the format's own terms ("byte 1024", "record 3 at byte 88",
    "row 17, column Fx"); ``problem`` says what is wrong there.
    """

    def __init__(self, path: str | Path, place: str, problem: str) -> None:
        self.path = str(path)
        self.place = place
        self.problem = problem
        super().__init__(f"{self.path}: {place}: {problem}" if place else f"{self.path}: {problem}")


class Damaged(Exception):
    """Raised inside a reader at the point of damage; the reader turns it into a
    ``LogReadError`` or, when salvaging, into a warning after the readable part."""

    def __init__(self, place: str, problem: str) -> None:
        self.place = place
        self.problem = problem
        super().__init__(f"{place}: {problem}")
