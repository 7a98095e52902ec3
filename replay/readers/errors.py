"""Errors that readers raise: each names the file, the place in it and the problem."""

from __future__ import annotations

import re
from pathlib import Path

MAX_PROBLEM = 400  # characters of a problem kept in a message; the rest is cut with "..."
_ESCAPES = re.compile(r"(?:\\x[0-9a-fA-F]{2}|\\u[0-9a-fA-F]{4}|\\[0-7]{3})+")


def one_line(text: object, limit: int = MAX_PROBLEM) -> str:
    """``text`` as one printable line: line breaks become "; ", bytes that are not text (and the
    ``\\xNN`` escapes a ``repr`` makes of them) become "?", and it is cut at ``limit`` characters.

    Library messages (YAML, sqlite, pyarrow, rosbags) run over lines and quote what they could
    not parse; a message must name the place and the problem, never echo a file's raw bytes."""
    s = str(text)
    s = "; ".join(part.strip() for part in s.splitlines() if part.strip())
    s = _ESCAPES.sub("?", s)
    s = "".join(c if c.isprintable() and c != "\ufffd" else "?" for c in s)
    s = re.sub(r"\?{2,}", "??", s)
    if len(s) > limit:
        s = s[: limit - 3].rstrip() + "..."
    return s


class LogReadError(Exception):
    """A log could not be read.

    ``place`` says where, in the format's own terms ("byte 1024", "record 3 at byte 88",
    "row 17, column Fx"); ``problem`` says what is wrong there.
    """

    def __init__(self, path: str | Path, place: str, problem: str) -> None:
        self.path = str(path)
        self.place = one_line(place, 200)
        self.problem = one_line(problem)
        place, problem = self.place, self.problem
        super().__init__(f"{self.path}: {place}: {problem}" if place else f"{self.path}: {problem}")


class Damaged(Exception):
    """Raised inside a reader at the point of damage; the reader turns it into a
    ``LogReadError`` or, when salvaging, into a warning after the readable part."""

    def __init__(self, place: str, problem: str) -> None:
        self.place = one_line(place, 200)
        self.problem = one_line(problem)
        super().__init__(f"{place}: {problem}")
