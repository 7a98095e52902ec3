"""A long fuzz campaign in shards: each run of ``replay.testing.fuzz_campaign`` adds some.

Input ``i`` of a campaign seed is the same bytes on every machine, so a campaign of 10^6 inputs
per reader can be read in pieces, by several runs and processes, and added up. A *shard* is the
JSON of one run for one target: the seed, the input ranges read (``[start, end)``), the outcomes,
the seconds, and the *digest* of what decided them:

- the code under test and the harness (``DIGESTED``: the readers of the formats the target
  reads, the readers' shared modules, the log, the label store and bodies, the fuzzer), file by
  file;
- the versions of the libraries the readers stand on (``LIBRARIES``), of Python and of sqlite;
- the bytes of the target's seed files.

A shard counts only while its digest is the current one: a change to a reader, a library
upgrade or a new seed file makes the older shards *stale*, and that target's campaign starts
again.
``summary`` adds up the current shards per target; shards that overlap are refused rather than
counted twice.
"""

from __future__ import annotations

import hashlib
import json
import platform
import sqlite3
import time
from collections.abc import Iterable
from importlib import metadata
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
#: the outcomes an input can have (``replay.testing.fuzz`` names them), counted in each shard
OUTCOMES = OK, HANDLED, UNHANDLED = ("ok", "handled", "unhandled")

#: the files whose bytes decide how an input is read and classified (folders: every .py below),
#: less the modules of formats a target does not read (``FORMAT_MODULES``)
DIGESTED = (
    "replay/readers",
    "replay/log.py",
    "replay/atomic.py",
    "replay/plugins.py",
    "replay/labeling/store.py",
    "replay/labeling/bodies.py",
    "replay/labeling/schema.py",
    "replay/testing/fuzz.py",
)
#: each format's own reader modules. A target's digest holds those of the formats it reads
#: (``Target.formats``), so that fixing the ROS1 reader does not start the MCAP campaign again: a
#: mutated MCAP file reaches the ROS1 reader only if its first 13 bytes become ``#ROSBAG V2.0``.
#: The writers are in no digest: they make the corpus, whose bytes are hashed instead.
FORMAT_MODULES = {
    "mcap": ("mcap.py",),
    "ros1": ("rosbag1.py",),
    "ros2": ("rosbag2.py",),
    "table": ("tabular.py", "table_layout.py"),
    "writers": ("writers.py", "encode.py", "tabular_write.py", "recover.py"),
}
LIBRARIES = ("rosbags", "pyarrow", "zstandard", "lz4", "PyYAML", "numpy")
GOAL = 1_000_000  # inputs per binary reader with none unhandled: the campaign's target


def merge_ranges(spans: Iterable[Iterable[int]]) -> list[list[int]]:
    """[start, end) ranges sorted, with touching and overlapping ones joined."""
    out: list[list[int]] = []
    for a, b in sorted((int(a), int(b)) for a, b in spans):
        if b <= a:
            continue
        if out and a <= out[-1][1]:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return out


def code_digest(formats: Iterable[str], root: Path = ROOT) -> str:
    """sha256 of the ``DIGESTED`` files (paths and bytes) that a target reading ``formats`` runs,
    the library versions, and Python's and sqlite's."""
    keep = {m for f in formats for m in FORMAT_MODULES[f]}
    skip = {m for mods in FORMAT_MODULES.values() for m in mods} - keep
    h = hashlib.sha256()
    for entry in DIGESTED:
        base = root / entry
        files = sorted(base.rglob("*.py")) if base.is_dir() else [base]
        for f in files:
            if f.parent.name == "readers" and f.name in skip:
                continue
            h.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
    for lib in LIBRARIES:
        try:
            version = metadata.version(lib)
        except metadata.PackageNotFoundError:
            version = "-"
        h.update(f"{lib}=={version}\0".encode())
    h.update(f"python {platform.python_version()}, sqlite {sqlite3.sqlite_version}".encode())
    return h.hexdigest()


def target_digest(seed_files: Iterable[Path], code: str) -> str:
    """The shard digest of a target: ``code`` and the bytes of its seed files.

    Only the files' names are hashed with their bytes, not their folders: the public bags lie
    elsewhere on each machine."""
    h = hashlib.sha256(code.encode())
    for f in seed_files:
        h.update(f.name.encode() + b"\0" + hashlib.sha256(f.read_bytes()).digest())
    return h.hexdigest()


def write_shard(
    folder: Path, target: str, seed: int, report: dict[str, Any], digest: str, command: str, jobs: int
) -> Path:
    """One run's shard for ``target``, named by its seed and first and last inputs.

    ``report`` is a campaign's report as JSON (``replay.testing.fuzz.Report.to_json``)."""
    folder.mkdir(parents=True, exist_ok=True)
    spans = report["ranges"].get(target, [])
    lo, hi = (spans[0][0], spans[-1][1]) if spans else (0, 0)
    counts = report["counts"].get(target, dict.fromkeys(OUTCOMES, 0))
    doc = {
        "target": target,
        "seed": seed,
        "ranges": spans,
        "inputs": sum(b - a for a, b in spans),
        **counts,
        "seconds": report["seconds"].get(target, 0.0),
        "jobs": jobs,
        "digest": digest,
        "command": command,
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "machine": f"Python {platform.python_version()}, {platform.machine()}",
        "unhandled_inputs": [u for u in report["unhandled"] if u.get("target") == target][:50],
    }
    path = folder / f"{target}-seed{seed}-{lo:07d}-{hi:07d}.json"
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(doc, indent=1) + "\n")
    tmp.replace(path)
    return path


def load_shards(folder: Path) -> list[dict[str, Any]]:
    """Every shard in ``folder``, each with its ``file`` name added."""
    out = []
    for f in sorted(folder.glob("*.json")) if folder.is_dir() else []:
        doc = json.loads(f.read_text())
        doc["file"] = f.name
        out.append(doc)
    return out


def coverage(shards: Iterable[dict[str, Any]], target: str, seed: int, digest: str) -> list[list[int]]:
    """The input ranges of ``target`` and ``seed`` that current shards cover.

    Raises ``ValueError`` naming two shards that read the same input."""
    spans: list[tuple[int, int, str]] = []
    for s in shards:
        if s["target"] == target and s["seed"] == seed and s["digest"] == digest:
            spans += [(a, b, s["file"]) for a, b in s["ranges"]]
    spans.sort()
    for (_, b1, f1), (a2, _, f2) in zip(spans, spans[1:], strict=False):
        if a2 < b1:
            raise ValueError(f"shards {f1} and {f2} both read input {a2} of {target}, seed {seed}")
    return merge_ranges((a, b) for a, b, _ in spans)


def gaps(covered: list[list[int]], n: int) -> list[list[int]]:
    """The ranges of ``[0, n)`` that ``covered`` (merged, sorted) leaves out."""
    out, at = [], 0
    for a, b in covered:
        if a >= n:
            break
        if a > at:
            out.append([at, a])
        at = max(at, b)
    if at < n:
        out.append([at, n])
    return out


def summary(folder: Path, digests: dict[str, str], binary: Iterable[str]) -> dict[str, Any]:
    """The current shards of ``folder`` added up per target (``digests``: target -> digest);
    the goal is met when every target in ``binary`` has it."""
    binary = tuple(binary)
    shards = load_shards(folder)
    readers: dict[str, Any] = {}
    for name, digest in digests.items():
        mine = [s for s in shards if s["target"] == name]
        current = [s for s in mine if s["digest"] == digest]
        seeds = sorted({s["seed"] for s in current})
        for seed in seeds:
            coverage(current, name, seed, digest)  # refuses overlapping shards
        counts = {k: sum(s[k] for s in current) for k in OUTCOMES}
        inputs = sum(counts.values())
        seconds = sum(s["seconds"] * s.get("jobs", 1) for s in current)
        readers[name] = {
            "inputs": inputs,
            **counts,
            "seeds": seeds,
            "shards": len(current),
            "stale_shards": len(mine) - len(current),
            "process_seconds": round(seconds, 1),
            "inputs_per_process_s": round(inputs / seconds, 1) if seconds else None,
            "binary": name in binary,
            "goal_met": name in binary and inputs >= GOAL and counts[UNHANDLED] == 0,
            "digest": digest,
        }
    chosen = [r for n, r in readers.items() if n in binary]
    return {
        "goal": f"{GOAL:,} inputs per binary reader, none unhandled",
        "goal_met": bool(chosen) and all(r["goal_met"] for r in chosen),
        "total_inputs": sum(r["inputs"] for r in readers.values()),
        "total_unhandled": sum(r[UNHANDLED] for r in readers.values()),
        "readers": readers,
    }
