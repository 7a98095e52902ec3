"""Rebuild the reference reports of our studies' presets into ``reports/<study>/``.

Each study's preset runs at its full design, except where that takes longer than about ten
minutes here (``REDUCED`` says what is cut and why). The run goes to a temporary folder; kept
here are the results (``metrics.parquet``, ``design.json`` without the recordings), the training
step's tables, and the report rebuilt from them (``report.md``, ``report.html``, ``figures/``,
``summary.json``, ``findings.json``). ``README.md`` gets one table over the studies: each
published finding and whether it holds here.

    python reports/build.py                 # all (``make reports``)
    python reports/build.py --only assembly # one
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

STUDIES = ("assembly", "comanipulation", "pick-and-place", "cotransport")
#: designs cut to fit about ten minutes here, with the reason (the environment variables the preset reads)
REDUCED = {
    "cotransport": (
        {"REPLAY_COTRANSPORT_STEPS": "1000"},
        "1000 training steps per model instead of the preset's 5000 (the three trainings take 15 "
        "minutes at 5000 on this 2-core machine); every other part of the design is the preset's",
    ),
}
#: metrics.csv holds the same rows as metrics.parquet; sensitivity.json the partner grid's findings
KEEP = ("metrics.parquet", "design.json", "questionnaire.csv", "scales.toml", "sensitivity.json")
KEEP_TRAIN = ("table43.md", "openloop.md", "openloop.json")


def build(name: str, executor: str = "dask") -> dict:
    from replay.report import build_report
    from replay.study_run import run_study

    env, why = REDUCED.get(name, ({}, ""))
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    out = HERE / name
    t0 = time.perf_counter()
    try:
        with tempfile.TemporaryDirectory(prefix=f"report-{name}-") as tmp:
            run_study(name, Path(tmp), executor=executor, progress=False)
            if out.exists():
                shutil.rmtree(out)
            (out / "train").mkdir(parents=True)
            for f in KEEP:
                if (Path(tmp) / f).is_file():
                    shutil.copyfile(Path(tmp) / f, out / f)
            for f in KEEP_TRAIN:
                if (Path(tmp) / "train" / f).is_file():
                    shutil.copyfile(Path(tmp) / "train" / f, out / "train" / f)
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    design = json.loads((out / "design.json").read_text())
    design.pop("recordings", None)  # the recordings stay with a run: too large to keep here
    if why:
        design.setdefault("notes", []).append(f"Reference report of a reduced design: {why}.")
    design["provenance"]["command"] = f"python reports/build.py --only {name}"
    (out / "design.json").write_text(json.dumps(design, indent=2, sort_keys=True) + "\n")
    build_report(out)
    return {"name": name, "seconds": round(time.perf_counter() - t0), "reduced": why}


def readme(built: list[dict]) -> str:
    lines = [
        "# Reference reports",
        "",
        "Each study's preset, run by `make reports` (`python reports/build.py`), with our figures beside",
        "the published ones: `<study>/report.md` (and `.html`, `figures/`), `summary.json`,",
        "`findings.json` and the results they are built from (`metrics.parquet`, `design.json`).",
        "The test suite rebuilds the fastest one (assembly) and checks that its `metrics.parquet` is",
        'the committed one, byte for byte. "Across partner settings" is the study\'s sensitivity grid:',
        "the finding re-checked with other settings of the simulated person (each report's section",
        '"Sensitivity to the simulated partner" lists them).',
        "",
        "| study | finding | holds here | across partner settings | source |",
        "|---|---|---|---|---|",
    ]
    for name in STUDIES:
        f = HERE / name / "findings.json"
        if not f.is_file():
            continue
        for finding in json.loads(f.read_text()):
            claim, source = finding.get("claim"), finding.get("source", "")
            across = finding.get("sensitivity", {}).get("verdict", "not run")
            lines.append(
                f"| [{name}]({name}/report.md) | {claim} | {finding.get('result')} | {across} | {source} |"
            )
    lines += ["", "Designs:", ""]
    for b in built:
        lines.append(
            f"- **{b['name']}**: "
            + (f"reduced: {b['reduced']}." if b["reduced"] else "the preset's full design.")
        )
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", help="comma-separated studies (default: all)")
    ap.add_argument("--executor", default="dask", help="serial or dask (default)")
    args = ap.parse_args()
    names = args.only.split(",") if args.only else list(STUDIES)
    built = []
    for name in names:
        print(f"{name} ...", file=sys.stderr, flush=True)
        built.append(build(name, args.executor))
        print(f"{name}: {built[-1]['seconds']} s", file=sys.stderr, flush=True)
    record = HERE / "designs.json"
    known = json.loads(record.read_text()) if record.is_file() else {}
    known.update({b["name"]: b for b in built})
    record.write_text(json.dumps(known, indent=2, sort_keys=True) + "\n")
    (HERE / "README.md").write_text(readme([known[n] for n in STUDIES if n in known]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
