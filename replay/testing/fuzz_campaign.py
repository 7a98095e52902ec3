"""The long fuzz campaign, read in shards that add up across runs (``make fuzz``).

    python -m replay.testing.fuzz_campaign --shards benchmarks/fuzz_shards --fill \
        --inputs 1000000 --seed 1 --jobs 2 --targets ros1 --minutes 60
    python -m replay.testing.fuzz_campaign --shards benchmarks/fuzz_shards --summary

Each run reads, per target, the inputs it is given (``--start``, ``--inputs``) or, with ``--fill``,
those of ``[0, --inputs)`` that no current shard in ``--shards`` covers, with
``replay.testing.fuzz.campaign``, and writes what it read as one shard per target and range
(``replay.testing.fuzz_shards``). ``--summary`` reads nothing and adds the current shards up;
``--json`` writes that sum (``benchmarks/fuzz_campaign.json``).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

from . import fuzz_shards as fs
from .fuzz import BINARY, ROOT, UNHANDLED, Target, campaign, parse_targets, targets


def seed_files(t: Target) -> list[Path]:
    """The files of ``t``'s seeds: a bag seed is its whole folder."""
    out: list[Path] = []
    for s in t.seeds:
        out += sorted(p for p in s.path.iterdir() if p.is_file()) if s.member else [s.path]
    return out


def digests(every: dict[str, Target]) -> dict[str, str]:
    """Each target's current shard digest: its formats' code and its seeds' bytes."""
    return {n: fs.target_digest(seed_files(t), fs.code_digest(t.formats)) for n, t in every.items()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m replay.testing.fuzz_campaign", description=__doc__.split("\n\n")[0]
    )
    ap.add_argument("--shards", type=Path, required=True, help="the folder of shards (read and added to)")
    ap.add_argument("--inputs", type=int, default=1_000_000, help="inputs per target (default 10^6)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--start", type=int, default=0, help="without --fill: index of the first input")
    ap.add_argument("--fill", action="store_true", help="the inputs of [0, --inputs) not yet covered")
    ap.add_argument("--summary", action="store_true", help="add up the current shards; read nothing")
    ap.add_argument("--targets", default="", help="comma-separated (default: all)")
    ap.add_argument("--minutes", type=float, default=None, help="stop after this long in all")
    ap.add_argument("--jobs", type=int, default=1, help="processes reading at once (default 1)")
    ap.add_argument("--out", type=Path, default=ROOT / "tests" / "readers" / "fuzz_regressions")
    ap.add_argument("--json", type=Path, default=None, help="write the sum of the shards here")
    args = ap.parse_args(argv)
    names = parse_targets(ap, args.targets)
    command = " ".join(
        ["python -m replay.testing.fuzz_campaign", *(argv if argv is not None else sys.argv[1:])]
    )
    corpus = Path(tempfile.mkdtemp(prefix="replay-fuzz-corpus-"))
    try:
        every = targets(corpus)
        current = digests(every)  # the sum is of every target, whichever this run reads
        unhandled = 0 if args.summary else _read(args, names, current, corpus, command)
        try:
            doc = fs.summary(args.shards, current, BINARY)
        except ValueError as exc:  # two shards read the same inputs
            print(f"error: {args.shards}: {exc}", file=sys.stderr)
            return 2
    finally:
        shutil.rmtree(corpus, ignore_errors=True)
    if args.json:
        args.json.write_text(json.dumps({"command": command, **doc}, indent=1) + "\n")
    for name, r in doc["readers"].items():
        stale = f", {r['stale_shards']} stale" if r["stale_shards"] else ""
        print(
            f"{name:14s} {r['inputs']:>9,} inputs, {r[UNHANDLED]} unhandled ({r['shards']} shards{stale})"
            + ("  goal met" if r["goal_met"] else "")
        )
    print(f"goal ({doc['goal']}): {'met' if doc['goal_met'] else 'not met'}")
    return 1 if unhandled or doc["total_unhandled"] else 0


def _read(
    args: argparse.Namespace, names: list[str], current: dict[str, str], corpus: Path, command: str
) -> int:
    """Read this run's inputs, one shard per target and range; the number unhandled."""
    shards = fs.load_shards(args.shards)
    share = args.minutes * 60 / len(names) if args.minutes else None
    unhandled = 0
    for name in names:
        t0 = time.monotonic()
        try:
            covered = fs.coverage(shards, name, args.seed, current[name])
        except ValueError as exc:
            raise SystemExit(f"error: {args.shards}: {exc}") from None
        todo = fs.gaps(covered, args.inputs) if args.fill else [[args.start, args.start + args.inputs]]
        for a, b in todo:
            left = share - (time.monotonic() - t0) if share else None
            if left is not None and left <= 0:
                break
            print(f"{name}: inputs {a:,} to {b:,} of seed {args.seed}", flush=True)
            say = lambda s: print(s, flush=True)  # noqa: E731
            rep = campaign(b - a, args.seed, args.out, [name], a, corpus, say, left, jobs=args.jobs)
            path = fs.write_shard(
                args.shards, name, args.seed, rep.to_json(), current[name], command, args.jobs
            )
            unhandled += rep.counts[name][UNHANDLED]
            print(f"{name}: wrote {path}", flush=True)
    return unhandled


if __name__ == "__main__":
    sys.exit(main())
