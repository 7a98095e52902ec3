"""A ``Run``: what one pipeline decided over one log, with one seed; saved with provenance.

``outputs`` is a ``Log`` of the recorded streams (``intent/probs`` with one column per goal,
``intent/goal``, ``command/twist``, ``command/target``, ``command/target_id`` and one
``debug/<name>`` stream per debug array) plus events where the predicted goal or the robot's
target changes. ``world`` is the log replayed (open loop) or the world the closed loop
re-simulated. Saving writes Parquet files and ``manifest.json``: sha256 of every input file
and every output, the configuration, the seed and the package version, so that the same
inputs and seed give byte-identical files.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from .atomic import write_atomic
from .log import Log


@dataclass(frozen=True)
class RunConfig:
    pipeline: str
    seed: int
    rate_hz: float
    mode: str = "open"  # "open" or "closed"
    params: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class Run:
    config: RunConfig
    outputs: Log
    world: Log

    @property
    def log_id(self) -> str:
        return str(self.world.metadata.get("log_id", ""))


def sha256_file(path: str | Path) -> str:
    """sha256 of a file, or of a directory's files (names and bytes, in sorted order)."""
    p = Path(path)
    h = hashlib.sha256()
    files = sorted(f for f in p.rglob("*") if f.is_file()) if p.is_dir() else [p]
    for f in files:
        if p.is_dir():
            h.update(str(f.relative_to(p)).encode() + b"\0")
        with open(f, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()


def size_bytes(path: str | Path) -> int:
    """A file's size in bytes, or a directory's files' together (a ROS2 bag)."""
    p = Path(path)
    return sum(f.stat().st_size for f in p.rglob("*") if f.is_file()) if p.is_dir() else p.stat().st_size


def save_run(run: Run, out_dir: str | Path, inputs: list[str | Path] = (), extra: dict | None = None) -> Path:
    """Write ``outputs.parquet`` (and ``world.parquet`` for closed loop) and ``manifest.json``."""
    from . import __version__
    from .readers.tabular import write_parquet

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = {"outputs.parquet": run.outputs}
    if run.config.mode == "closed":
        files["world.parquet"] = run.world
    for name, log in files.items():
        write_parquet(log, out / name)
    manifest = {
        "package": "hrc-replay",
        "version": __version__,
        "config": asdict(run.config),
        "log_id": run.log_id,
        # hashes by file name: the same inputs give the same hashes wherever they lie
        "inputs": {Path(p).name: sha256_file(p) for p in inputs},
        "input_paths": [str(p) for p in inputs],  # as given on the command line
        "outputs": {name: sha256_file(out / name) for name in sorted(files)},
        **(extra or {}),
    }
    write_atomic(out / "manifest.json", json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    return out / "manifest.json"


def load_run(run_dir: str | Path, log_path: str | Path | None = None) -> Run:
    """A saved run; its world is the log it replayed (``log_path``, else the manifest's first input)."""
    from .prepare import prepare_log
    from .readers.tabular import read_table

    d = Path(run_dir)
    manifest = json.loads((d / "manifest.json").read_text())
    c = manifest["config"]
    config = RunConfig(c["pipeline"], int(c["seed"]), float(c["rate_hz"]), c["mode"], dict(c["params"]))
    outputs = read_table(d / "outputs.parquet")
    if config.mode == "closed":
        world = read_table(d / "world.parquet")
    else:
        given = log_path or (manifest.get("input_paths") or [None])[0]
        if given is None:
            raise ValueError(f"{d}: the manifest names no input log; pass --log")
        # read as it was replayed: through its mapping, a recorded station adopted
        mapping = manifest.get("mapping") if log_path is None else None
        world = prepare_log(given, mapping or None).log
    return Run(config, outputs, world)
