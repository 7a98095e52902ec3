"""Running a study: train what it trains, synthesise its trials or find its logs, compare.

``run_study`` does what ``replay compare --preset`` always did (shrinking, the training step, the
order in which participants meet the pipelines, the design the report shows), for any study:
ours from their study files, or a user's.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from .plugins import Registry, is_spec
from .study import Study, StudyError, get_study


def write_trials(
    scenario: str,
    participants: int,
    trials: int,
    folder: Path,
    condition: str = "",
    seed: int = 0,
    first: int = 1,
    partner: dict[str, float] | None = None,
) -> list[Path]:
    """Synthesise every (participant, trial) of ``scenario`` into ``folder`` as ``<log_id>.mcap``;
    trials are numbered from ``first``; ``partner`` sets the simulated partner's knobs."""
    from .readers.writers import write_log
    from .scenarios import synthesize_logs

    paths = []
    logs = synthesize_logs(
        scenario, participants, trials, seed=seed, condition=condition, first_trial=first, partner=partner
    )
    for log in logs:
        paths.append(folder / f"{log.metadata['log_id']}.mcap")
        write_log(log, paths[-1], "mcap")
    return paths


def latin_square(k: int) -> list[list[int]]:
    """A balanced Latin square (Williams design) of ``k`` conditions: row r is the order of the
    participants r, r + k, ...; for even ``k`` every condition follows every other once."""
    first, lo, hi = [0], 1, k - 1
    while len(first) < k:
        first.append(lo)
        lo += 1
        if len(first) < k:
            first.append(hi)
            hi -= 1
    return [[(c + r) % k for c in first] for r in range(k)]


def shrunk_training(full: tuple[int, int], train: tuple[int, int], n_p: int, n_t: int) -> tuple[int, int]:
    """The training design (``train``: participants, trials) scaled with the test design shrunk
    from ``full`` to ``(n_p, n_t)``: participants in proportion (at least 2), and every training
    scenario at least once (16 trials) when the trials were cut."""
    if (n_p, n_t) == full:
        return train
    tp = max(2, -(-train[0] * n_p // full[0]))
    tt = train[1] if n_t == full[1] else max(16, train[1] * n_t // full[1])
    return min(tp, train[0]), min(tt, train[1])


def condition_order(study: Study, participants: int) -> dict[str, list[str]]:
    """The order in which each participant meets the pipelines (``order``), recorded in the design;
    {} when the study sets none."""
    names = [p.name for p in study.pipelines]
    if study.order == "latin-square":
        rows = latin_square(len(names))
        return {str(p): [names[i] for i in rows[(p - 1) % len(rows)]] for p in range(1, participants + 1)}
    if study.order == "random":
        import numpy as np

        # seeded per participant, so the design is the same on every run and machine
        return {
            str(p): [names[i] for i in np.random.default_rng([p, 0x0DE]).permutation(len(names))]
            for p in range(1, participants + 1)
        }
    return {}


def _scenario_name(spec: str) -> str:
    """The scenario's own name (a study may name it by a spec), for the report."""
    if not spec or not is_spec(spec):
        return spec
    from .scenarios import get_scenario

    return get_scenario(spec).name


def _study_logs(study: Study) -> list[Path]:
    """The study's own logs: its glob, relative to the study file's folder."""
    from .report.compare import find_logs

    assert study.logs is not None
    glob = Path(study.logs.glob).expanduser()
    try:
        return find_logs(glob if glob.is_absolute() else study.folder / glob)
    except FileNotFoundError:
        where = study.source or study.name
        raise StudyError(where, "logs.glob", f"{study.logs.glob!r} finds no logs") from None


def _study_mapping(study: Study) -> Path | None:
    """The mapping that reads the study's logs, relative to the study file's folder."""
    if study.logs is None or not study.logs.mapping:
        return None
    path = study.folder / Path(study.logs.mapping).expanduser()
    if not path.is_file():
        raise StudyError(study.source or study.name, "logs.mapping", f"{study.logs.mapping!r}: no such file")
    return path


def run_study(
    study: str | Path | Study,
    out: Path,
    participants: int | None = None,
    trials: int | None = None,
    executor: str = "serial",
    workers: int = 2,
    scheduler: str | None = None,
    progress: bool = True,
    retrain: bool = False,
    sensitivity: bool | None = None,
) -> tuple[Path, Path]:
    """Run a study's whole design into ``out``: train what it trains, synthesise its trials (fewer
    with ``participants``/``trials``; the report says it was shrunk) or find its logs, compare its
    pipelines, write the report. Returns the report's two files.

    A training step may keep what it trained into ``out/train`` before from the same data,
    configuration and code (the co-transport policies do); ``retrain`` removes ``out/train`` first.
    A study with a ``[sensitivity]`` grid runs it first (:func:`run_sensitivity`) when its design is
    not shrunk, or when ``sensitivity`` is True; False never runs it."""

    s = get_study(study)
    out = Path(out)
    if s.logs is not None and (participants or trials):
        problem = "--participants/--trials shrink synthesised trials; this study reads its own logs"
        raise StudyError(s.source or s.name, "logs", problem)
    n_p, n_t = participants or s.participants, trials or s.trials
    if n_p > s.participants or n_t > s.trials:
        raise ValueError(
            f"study {s.name} has {s.participants} participants and {s.trials} trials; "
            "--participants/--trials can only shrink it"
        )
    # the user's logs and mapping are checked before any work (a training step takes minutes)
    logs, mapping = (_study_logs(s), _study_mapping(s)) if s.logs is not None else ([], None)
    shrunk = (n_p, n_t) != (s.participants, s.trials)
    grid = s.sensitivity is not None and (sensitivity or (sensitivity is None and not shrunk))
    if grid:
        check_sensitivity(s)
    params = s.params()
    trained_design: dict[str, Any] = {}
    if s.training is not None:
        from .plugins import load_spec

        t = s.training
        if retrain and (out / "train").is_dir():
            import shutil

            shutil.rmtree(out / "train")
        tp, tt = shrunk_training((s.participants, s.trials), (t.participants, t.trials), n_p, n_t)
        trained, trained_design = load_spec(s.spec(t.step))(out / "train", tp, tt, progress)
        for pipe, extra in trained.items():
            params.setdefault(pipe, {}).update(extra)
    design = _design(s, n_p, n_t, trained_design)
    if s.sensitivity is not None:
        if grid:
            run_sensitivity(s, out, params, n_p, n_t, executor, workers, scheduler, progress)
            design["sensitivity"] = SENSITIVITY_FILE
        else:
            why = "the design was shrunk" if sensitivity is None else "it was turned off"
            design["sensitivity_note"] = (
                f"Not run: {why} (`replay compare --study ... --sensitivity` runs the grid of "
                f"{len(s.sensitivity.settings())} partner settings)."
            )
    if s.logs is None:
        logs = write_trials(s.spec(s.scenario), n_p, n_t, out / "logs", s.condition, first=s.first_trial)
    how = {"executor": executor, "workers": workers, "scheduler": scheduler, "progress": progress}
    return _compare(s, logs, out, design, params, how, mapping)


def _compare(
    s: Study,
    logs: list[Path],
    out: Path,
    design: dict[str, Any],
    params: dict[str, dict[str, Any]],
    how: dict[str, Any],
    mapping: Path | None = None,
    report: bool = True,
) -> tuple[Path, Path]:
    """``run_comparison`` of the study's pipelines over ``logs``; ``how`` holds the executor,
    workers, scheduler and progress."""
    from .report.compare import run_comparison

    return run_comparison(
        logs,
        s.pipeline_names(),
        out,
        seeds=s.seeds,
        closed_loop=s.closed_loop,
        design=design,
        params=params,
        metrics_chosen=[s.spec(m) for m in s.metrics] or None,  # specs from the study file's folder
        # synthesised logs name their registered scenario; a spec, or the user's own logs, need it
        # named (the spec travels to every worker)
        scenario=s.spec(s.scenario) if s.closed_loop and (s.logs or is_spec(s.scenario)) else "",
        mapping=mapping,
        report=report,
        **_hand_over_args(s),
        **how,
    )


def _hand_over_args(s: Study) -> dict[str, Any]:
    """``run_comparison``'s hand-over arguments from the study's ``[hand_over]`` (paths from its folder)."""
    h = s.hand_over
    if h is None:
        return {}
    return {
        "from_s": h.from_s,
        "partner": str((s.folder / h.partner).resolve()) if h.partner else None,
        "recorded_pipeline": s.spec(h.recorded_pipeline),
    }


def _design(s: Study, n_p: int, n_t: int, trained: dict[str, Any]) -> dict[str, Any]:
    """What the report shows of the design (the keys ``--preset`` always wrote, so its reports
    stay the same), and the study file's hash for provenance."""
    design: dict[str, Any] = {"preset": s.name, "scenario": _scenario_name(s.spec(s.scenario))}
    if s.logs is None:
        shrunk = (n_p, n_t) != (s.participants, s.trials)
        design["shrunk"] = (
            f"yes: {n_p} of {s.participants} participants, {n_t} of {s.trials} trials" if shrunk else "no"
        )
    design.update(
        references=list(s.references),
        findings=list(s.findings),
        analysis=s.analysis,
        **({"unit": s.unit} if s.unit != "participant" else {}),
        notes=list(s.notes),
        **({"mixed_model": dict(s.mixed_model)} if s.mixed_model else {}),
        **trained,
    )
    order = condition_order(s, n_p)
    if order:
        design["condition_order"] = order
    if s.source is not None:
        sha = hashlib.sha256(s.source.read_bytes()).hexdigest()
        design["provenance"] = {"study": f"{s.source.name} sha256:{sha}"}
    return design


#: the file in a study's folder that holds its sensitivity grid's results
SENSITIVITY_FILE = "sensitivity.json"


def setting_label(setting: dict[str, float]) -> str:
    """A partner setting as the report lists it: ``reaction 0.5, watchfulness 1.5``."""
    return ", ".join(f"{k} {v:g}" for k, v in setting.items())


def check_sensitivity(s: Study) -> None:
    """Every knob of the study's grid is one of its scenario's partner knobs (a StudyError naming
    the key otherwise), checked before any work."""
    from .scenarios import check_partner, get_scenario

    scen = get_scenario(s.spec(s.scenario))
    for knob, _ in s.sensitivity.partner if s.sensitivity else ():
        try:
            check_partner(scen, {knob: 1.0})
        except ValueError as exc:
            raise StudyError(s.source or s.name, f"sensitivity.partner.{knob}", str(exc)) from None


def run_sensitivity(
    s: Study,
    out: Path,
    params: dict[str, dict[str, Any]],
    n_p: int,
    n_t: int,
    executor: str = "serial",
    workers: int = 2,
    scheduler: str | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Re-run the study's comparison at every setting of its ``[sensitivity]`` grid (synthesised
    trials with that simulated partner, the pipelines' parameters ``params`` as trained for the main
    design) into ``out/sensitivity/S<j>``, check every finding at each, and write
    ``out/sensitivity.json``. The design per setting is the grid's own, at most ``n_p`` x ``n_t``."""
    import json
    import sys

    import pandas as pd

    from .atomic import write_text_atomic
    from .report import findings

    assert s.sensitivity is not None
    grid = s.sensitivity
    check_sensitivity(s)
    p, t = min(grid.participants or n_p, n_p), min(grid.trials or n_t, n_t)
    settings = grid.settings()
    rows = []
    for j, setting in enumerate(settings, 1):
        folder = out / "sensitivity" / f"S{j}"
        if progress:
            print(f"sensitivity S{j} of {len(settings)}: {setting_label(setting)}", file=sys.stderr)
        logs = write_trials(
            s.spec(s.scenario), p, t, folder / "logs", s.condition, first=s.first_trial, partner=setting
        )
        how = {"executor": executor, "workers": workers, "scheduler": scheduler, "progress": progress}
        design = {**_design(s, p, t, {}), "partner": setting}
        summary_path, _ = _compare(s, logs, folder, design, params, how, report=False)
        values = pd.read_parquet(folder / "metrics.parquet")  # for a finding that pools the runs
        checked = findings.check_all(list(s.findings), json.loads(summary_path.read_text()), values)
        rows.append(
            {
                "partner": setting,
                "label": setting_label(setting),
                "folder": str(folder.relative_to(out)),
                "findings": [{k: f[k] for k in ("claim", "result", "detail")} for f in checked],
            }
        )
    result = {
        "participants": p,
        "trials": t,
        "knobs": {k: list(v) for k, v in grid.partner},
        "settings": rows,
    }
    write_text_atomic(out / SENSITIVITY_FILE, json.dumps(result, indent=2, sort_keys=True) + "\n")
    return result


#: demos: a study's walk through its fixtures (``replay demo``), ``demo(out) -> lines to print``
DEMOS: Registry[Callable[[Path], Iterator[str]]] = Registry("demos", "demo")


def run_demo(out: Path, name: str | None = None) -> Iterator[str]:
    """Run the demo ``name`` (group ``hrc_replay.demos``; default: the only one installed) into ``out``."""
    if name is None:
        known = DEMOS.names()
        if len(known) != 1:
            raise ValueError(f"{len(known)} demos are installed ({', '.join(known)}): choose one with --name")
        name = known[0]
    yield from DEMOS.get(name)(out)


__all__ = [
    "DEMOS",
    "condition_order",
    "latin_square",
    "run_demo",
    "run_sensitivity",
    "run_study",
    "shrunk_training",
    "write_trials",
]
