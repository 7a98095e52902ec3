"""Every preset's ``metrics.parquet``, hashed: the check that a refactoring changed no result.

Runs each study preset shrunk to a small design (2 participants x 2 trials; the co-transport
training cut to a few steps through its two environment variables) and prints, or writes, the
sha256 of each ``metrics.parquet``. ``--check FILE`` compares with hashes written before, and exits 1
on any difference::

    python benchmarks/preset_identity.py --write benchmarks/preset_identity.json   # before a change
    python benchmarks/preset_identity.py --check benchmarks/preset_identity.json   # after it

It imports ``replay`` from the working directory first, so it can be run from a checkout of an
older commit (``git worktree add``) with the same virtualenv.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, os.getcwd())

#: the co-transport training, cut for a quick check (the preset's results are then not the study's)
os.environ.setdefault("REPLAY_COTRANSPORT_STEPS", "20")
os.environ.setdefault("REPLAY_COTRANSPORT_CONFIG", '{"width": 16, "heads": 2, "ff": 32}')

PARTICIPANTS, TRIALS = 2, 2


def preset_names() -> list[str]:
    from replay.study import studies

    return sorted(n for n, s in studies().items() if s.logs is None)


def run_one(name: str, root: Path) -> str:
    from replay.study import get_study
    from replay.study_run import run_study

    out = root / name
    p = get_study(name)
    run_study(name, out, min(PARTICIPANTS, p.participants), min(TRIALS, p.trials), progress=False)
    return hashlib.sha256((out / "metrics.parquet").read_bytes()).hexdigest()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--write", type=Path, help="write the hashes to this JSON file")
    ap.add_argument("--check", type=Path, help="compare with the hashes in this JSON file")
    ap.add_argument("--only", help="comma-separated presets (default: all)")
    args = ap.parse_args()
    import replay

    print(f"replay from {Path(replay.__file__).parent}", file=sys.stderr)
    names = args.only.split(",") if args.only else preset_names()
    hashes: dict[str, str] = {}
    with tempfile.TemporaryDirectory(prefix="preset-identity-") as tmp:
        for name in names:
            t0 = time.perf_counter()
            hashes[name] = run_one(name, Path(tmp))
            print(f"{name}: {hashes[name]} ({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    record = {
        "participants": PARTICIPANTS,
        "trials": TRIALS,
        "metrics_parquet_sha256": hashes,
        "libraries": libraries(),
    }
    if args.write:
        args.write.write_text(json.dumps(record, indent=2, sort_keys=True) + "\n")
    if args.check:
        written = json.loads(args.check.read_text())
        before = written["metrics_parquet_sha256"]
        if written.get("libraries", {}) != record["libraries"]:
            # a newer pyarrow writes the same table in other bytes; numpy or pin move last bits
            print(f"note: written with {written.get('libraries')}, checked with {record['libraries']}")
        diff = [n for n in names if before.get(n) != hashes[n]]
        for n in diff:
            print(f"DIFFERENT: {n}: {before.get(n)} before, {hashes[n]} now")
        print(f"{len(names) - len(diff)} of {len(names)} presets byte-identical")
        return 1 if diff else 0
    print(json.dumps(record, indent=2, sort_keys=True))
    return 0


def libraries() -> dict[str, str]:
    """The versions that decide the bytes beside the code: the Parquet writer and the numerics."""
    from importlib import metadata

    return {lib: metadata.version(lib) for lib in ("pyarrow", "numpy", "pin", "scipy")}


if __name__ == "__main__":
    sys.exit(main())
