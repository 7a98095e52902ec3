"""The label store: one versioned file per (log, annotator), written atomically, with history.

Layout under the store's root::

    <log_id>/<annotator>.json                 the current version
    <log_id>/<annotator>.history/v000003.json every version ever saved (undo reads these)

A save names the version it was based on; if the file on disk is newer (a second tab, a
second person), the save is refused with ``LabelConflict`` and nothing changes. Each file is
written to a temporary file, flushed to disk and renamed into place, so a process killed in
the middle of a save leaves the previous version intact. A lock file serialises the
check-and-write between processes.
"""

from __future__ import annotations

import fcntl
import json
import re
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from ..atomic import write_atomic
from ..log import Segment, shown

FORMAT = "hrc-replay/labels"
_SAFE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$")


class LabelConflict(Exception):
    """A save based on an older version than the one stored."""


@dataclass(frozen=True)
class LabelDoc:
    """One annotator's labels of one log, at one version (0: nothing saved yet)."""

    log_id: str
    annotator: str
    segments: tuple[Segment, ...] = ()
    version: int = 0
    label_set: str = ""
    note: str = ""  # what this version did ("save", "undo of v3", ...)
    suggested: tuple[bool, ...] = field(default_factory=tuple)  # per segment: a suggestion not yet accepted

    def to_json(self) -> dict:
        return {
            "format": FORMAT,
            "log_id": self.log_id,
            "annotator": self.annotator,
            "version": self.version,
            "label_set": self.label_set,
            "note": self.note,
            "segments": [s.to_json() for s in self.segments],
            "suggested": list(self.suggested),
        }

    @staticmethod
    def from_json(d: Any, where: str = "") -> LabelDoc:
        """A label document from its JSON form; anything else is a one-line ``ValueError`` naming
        ``where`` (the file) and the field."""
        if not isinstance(d, dict) or d.get("format") != FORMAT:
            got = str(d.get("format")) if isinstance(d, dict) else f"a JSON {type(d).__name__}"
            raise ValueError(f"{where}: not a label file (format {shown(got)})")
        try:
            segments = d["segments"]
            if not isinstance(segments, list):
                raise ValueError("'segments' is not a list")
            segs = []
            for i, s in enumerate(segments):
                try:
                    segs.append(Segment.from_json(s))
                except ValueError as exc:
                    raise ValueError(f"segment {i}: {exc}") from None
            version = d["version"]
            if isinstance(version, bool) or not isinstance(version, int):
                raise ValueError(f"'version' is an integer, not {shown(version)}")
            suggested = d.get("suggested", ())
            if not isinstance(suggested, list | tuple) or len(suggested) not in (0, len(segs)):
                raise ValueError("'suggested' is a list of flags, one per segment")
            return LabelDoc(
                str(d["log_id"]),
                str(d["annotator"]),
                tuple(segs),
                version,
                str(d.get("label_set", "")),
                str(d.get("note", "")),
                tuple(bool(f) for f in suggested),
            )
        except KeyError as exc:
            raise ValueError(f"{where}: a label file needs {exc.args[0]!r}") from None
        except ValueError as exc:
            raise ValueError(f"{where}: {' '.join(str(exc).split())}") from None


def _name(kind: str, value: str) -> str:
    # names become file names: refuse anything that could climb out of the store
    if not _SAFE.match(value):
        raise ValueError(f"{kind} {value!r} is not a safe name (letters, digits, '.', '_', '-')")
    return value


class LabelStore:
    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)

    def _paths(self, log_id: str, annotator: str) -> tuple[Path, Path]:
        folder = self.root / _name("log id", log_id)
        a = _name("annotator", annotator)
        return folder / f"{a}.json", folder / f"{a}.history"

    @contextmanager
    def _locked(self, log_id: str, annotator: str) -> Iterator[None]:
        current, _ = self._paths(log_id, annotator)
        current.parent.mkdir(parents=True, exist_ok=True)
        with open(current.with_suffix(".lock"), "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(lock, fcntl.LOCK_UN)

    def load(self, log_id: str, annotator: str) -> LabelDoc:
        current, _ = self._paths(log_id, annotator)
        if not current.is_file():
            return LabelDoc(log_id, annotator)
        try:
            data = json.loads(current.read_text(encoding="utf-8"))
        except UnicodeDecodeError as exc:
            raise ValueError(f"{current}: a damaged label file: byte {exc.start} is not UTF-8") from None
        except json.JSONDecodeError as exc:
            raise ValueError(f"{current}: a damaged label file: line {exc.lineno}: {exc.msg}") from None
        return LabelDoc.from_json(data, str(current))

    def annotators(self, log_id: str) -> list[str]:
        folder = self.root / _name("log id", log_id)
        return sorted(p.stem for p in folder.glob("*.json")) if folder.is_dir() else []

    def save(self, doc: LabelDoc, note: str = "save") -> LabelDoc:
        """Store ``doc`` as the next version; ``doc.version`` is the version it was based on."""
        with self._locked(doc.log_id, doc.annotator):
            on_disk = self.load(doc.log_id, doc.annotator).version
            if on_disk != doc.version:
                raise LabelConflict(
                    f"labels of {doc.log_id} by {doc.annotator}: this edit is based on version "
                    f"{doc.version}, but version {on_disk} was saved meanwhile; reload and edit again"
                )
            new = replace(doc, version=on_disk + 1, note=note)
            current, history = self._paths(doc.log_id, doc.annotator)
            text = json.dumps(new.to_json(), indent=1, sort_keys=True) + "\n"
            history.mkdir(parents=True, exist_ok=True)
            # history first: a version is in the history before it becomes the current one
            write_atomic(history / f"v{new.version:06d}.json", text)
            write_atomic(current, text)
            return new

    def history(self, log_id: str, annotator: str) -> list[LabelDoc]:
        _, history = self._paths(log_id, annotator)
        files = sorted(history.glob("v*.json")) if history.is_dir() else []
        return [LabelDoc.from_json(json.loads(f.read_text(encoding="utf-8")), str(f)) for f in files]

    def undo(self, log_id: str, annotator: str, based_on: int) -> LabelDoc:
        """Restore the version before ``based_on`` as a new version (the history keeps both)."""
        versions = {d.version: d for d in self.history(log_id, annotator)}
        if based_on - 1 not in versions and based_on != 1:
            raise ValueError(f"labels of {log_id} by {annotator}: no version {based_on - 1} to go back to")
        previous = versions.get(based_on - 1, LabelDoc(log_id, annotator))
        return self.save(replace(previous, version=based_on), note=f"undo of v{based_on}")
