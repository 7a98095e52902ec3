"""Atomic writes: a result file is either the old one or the complete new one, never half.

The workbench's results (runs, sweeps, ``metrics.parquet/.csv``, ``design.json``,
``summary.json``, ``findings.json``, ``report.md/.html``, figures, label files, model files) go
through ``atomic_path`` / ``write_atomic``: the bytes are written to a temporary file in a private
folder beside the target (``.<name>.<random>/<name>``), flushed, and renamed over the target with
``os.replace``. A process killed mid-write leaves the old file (or none) under the final name; at
most a stale temporary folder with a dot name remains, which no reader of a results folder looks
at (it is never a run, a figure or a log of that folder).

Test hook: with the environment variable ``REPLAY_ATOMIC_KILL`` set to a file name (a glob, e.g.
``report.md`` or ``*.png``), optionally followed by ``@N`` for the N-th match (1 by default), the
process kills itself with SIGKILL after the temporary file of that target is complete and before
the rename, exactly as a crash at the worst moment would. Unset (always, outside tests), it costs
one dictionary look-up per file written.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def atomic_path(target: str | Path, directory: bool = False) -> Iterator[Path]:
    """Yield a temporary path beside ``target``; on success move it over ``target``.

    The temporary path lies in a private folder in the same directory (so the final rename
    is atomic), is flushed to disk before the rename, and is removed on failure, leaving an
    existing ``target`` untouched. ``directory=True`` is for outputs that are folders (a ROS2
    bag): the old folder is replaced whole.
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp_dir = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    tmp = tmp_dir / target.name
    try:
        yield tmp
        if tmp.is_file():
            with open(tmp, "rb") as f:
                os.fsync(f.fileno())  # the data is on disk before the name points at it
        if KILL_ENV in os.environ:
            _kill_hook(target)
        if directory and target.exists():
            shutil.rmtree(target) if target.is_dir() else target.unlink()
        os.replace(tmp, target)
    finally:
        shutil.rmtree(tmp_dir, ignore_errors=True)


#: The test hook's environment variable (see the module text).
KILL_ENV = "REPLAY_ATOMIC_KILL"
_kill_seen = [0]


def _kill_hook(target: Path) -> None:
    """SIGKILL this process when ``target`` is the one ``REPLAY_ATOMIC_KILL`` names (tests only)."""
    import fnmatch
    import signal

    pattern, _, nth = os.environ[KILL_ENV].partition("@")
    if not fnmatch.fnmatchcase(target.name, pattern):
        return
    _kill_seen[0] += 1
    if _kill_seen[0] >= int(nth or 1):
        os.kill(os.getpid(), signal.SIGKILL)


def write_atomic(path: str | Path, data: bytes | str) -> None:
    """Write ``data`` (text is UTF-8) to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data.encode() if isinstance(data, str) else data)


def write_text_atomic(path: str | Path, text: str) -> None:
    """``Path.write_text`` made atomic: the same bytes (the locale's encoding, no newline
    translation on POSIX), written to a temporary file and renamed into place."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def stale_temporaries(folder: str | Path) -> list[Path]:
    """The temporary folders that killed writers left in ``folder`` (recursively): dot-named
    ``.<name>.<random>`` folders that hold a file ``<name>``. Harmless (no reader looks at them) and
    removable once no writer runs there."""
    found = []
    for d in sorted(Path(folder).rglob(".*")):
        if d.is_dir() and "." in d.name[1:]:
            name = d.name[1:].rsplit(".", 1)[0]
            if (d / name).exists() or not any(d.iterdir()):
                found.append(d)
    return found
