"""What a training's result depends on, as digests: a kept model is only kept for the same ones.

``source_digest`` hashes the source files of the code that trains (the packages named), so a
change of that code trains again even where the package version stayed; ``file_digest`` hashes
the data files a step made or read.
"""

from __future__ import annotations

import hashlib
import importlib.util
from collections.abc import Iterable
from pathlib import Path


def source_digest(*modules: str) -> str:
    """sha256 over the ``.py`` files of each named module or package (names and bytes, sorted)."""
    h = hashlib.sha256()
    for name in modules:
        spec = importlib.util.find_spec(name)
        if spec is None or spec.origin is None:
            raise ValueError(f"{name}: no such module to hash")
        origin = Path(spec.origin)
        files = sorted(origin.parent.rglob("*.py")) if origin.name == "__init__.py" else [origin]
        for f in files:
            h.update(f"{name}:{f.relative_to(origin.parent)}".encode() + b"\0" + f.read_bytes())
    return h.hexdigest()


def file_digest(paths: Iterable[str | Path]) -> str:
    """sha256 over files' names and bytes, in the order given."""
    h = hashlib.sha256()
    for p in paths:
        p = Path(p)
        h.update(p.name.encode() + b"\0" + p.read_bytes())
    return h.hexdigest()
