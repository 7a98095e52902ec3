"""Study presets for ``replay compare --preset``: a view of the study files, by name.

A study's whole design (scenario, size, pipelines, seeds, published figures) lives in its study
file, ``replay/studies/<study>/*.toml``, read by :mod:`replay.study`. ``run_preset`` runs one by
name (``--participants`` and ``--trials`` shrink it for a quick look; the report then says it
was shrunk). ``PRESETS`` shows every registered study that synthesises its trials as a
:class:`Preset`, for code written against the literal designs this module used to hold.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from ..study import REGISTRY, Study, get_study
from ..study_run import latin_square as latin_square  # re-exported: callers import them from here
from ..study_run import run_study, shrunk_training
from ..study_run import write_trials as write_trials


@dataclass(frozen=True)
class Preset:
    name: str
    summary: str
    scenario: str
    participants: int
    trials: int
    pipelines: tuple[str, ...]
    seeds: int = 1
    closed_loop: bool = False
    #: published figures: {"metric", "pipeline", "published", "source"}
    references: tuple[dict, ...] = field(default_factory=tuple)
    #: published qualitative findings, checked in the report (``replay.report.findings``)
    findings: tuple[dict, ...] = field(default_factory=tuple)
    #: the condition the trials are synthesised under (for closed loop: the plan of each trial)
    condition: str = ""
    #: a training step run before the comparison (``TRAINING``), and the size of its design
    train: str = ""
    train_participants: int = 0
    train_trials: int = 0
    #: fixed pipeline parameters; a training step adds the trained models' paths
    params: dict = field(default_factory=dict)
    #: "latin-square": each participant meets the pipelines in a row of a balanced Latin square;
    #: "random": in an order drawn per participant (seeded, so the design is reproducible)
    order: str = ""
    #: "auto" or "rm-anova" (the study's repeated-measures ANOVA with Tukey HSD, whatever the data),
    #: or "anova-oneway" (the study's one-way ANOVA, with the paired test beside it)
    analysis: str = "auto"
    notes: tuple[str, ...] = ()
    #: a linear mixed model over several metrics (``replay.report.mixed``), e.g. idle time by agent
    mixed_model: dict = field(default_factory=dict)
    #: the number of the first compared trial (co-transport's plans are 101.., apart from its demos)
    first_trial: int = 1


def preset_of(study: Study) -> Preset:
    """A study's design as a :class:`Preset` (a training step named by its ``TRAINING`` name)."""
    t = study.training
    return Preset(
        study.name,
        study.summary,
        study.scenario,
        participants=study.participants,
        trials=study.trials,
        pipelines=tuple(p.name for p in study.pipelines),
        seeds=study.seeds,
        closed_loop=study.closed_loop,
        references=study.references,
        findings=study.findings,
        condition=study.condition,
        train=_training_name(t.step) if t else "",
        train_participants=t.participants if t else 0,
        train_trials=t.trials if t else 0,
        params={p.name: dict(p.params) for p in study.pipelines if p.params},
        order=study.order,
        analysis=study.analysis,
        notes=study.notes,
        mixed_model=dict(study.mixed_model),
        first_trial=study.first_trial,
    )


def _training_name(step: str) -> str:
    """The ``TRAINING`` name of the step a spec names (the spec itself for a user's step)."""
    from ..plugins import load_spec
    from .training import TRAINING

    fn = load_spec(step)
    return next((name for name, f in TRAINING.items() if f is fn), step)


class _Presets(Mapping[str, Preset]):
    """Every registered study that synthesises its trials, read when asked for (so that importing
    this module reads no study file)."""

    def _names(self) -> list[str]:
        return [n for n in REGISTRY.names() if REGISTRY.get(n).logs is None]

    def __getitem__(self, name: str) -> Preset:
        if name not in REGISTRY.names() or REGISTRY.get(name).logs is not None:
            raise KeyError(name)
        return preset_of(REGISTRY.get(name))

    def __iter__(self) -> Iterator[str]:
        return iter(self._names())

    def __len__(self) -> int:
        return len(self._names())


PRESETS: Mapping[str, Preset] = _Presets()

#: the pipelines of our studies by the names this module used to export
_PIPELINES = {"COMANIP_MODES": "comanipulation", "ASSEMBLY": "assembly", "COTRANSPORT": "cotransport"}
_PIPELINES["PICK"] = "pick-and-place"


def __getattr__(name: str) -> tuple[str, ...]:
    if name in _PIPELINES:
        return PRESETS[_PIPELINES[name]].pipelines
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _shrunk_training(preset: Preset, n_p: int, n_t: int) -> tuple[int, int]:
    """The preset's training design scaled with its test design (``replay.study.shrunk_training``)."""
    full, train = (preset.participants, preset.trials), (preset.train_participants, preset.train_trials)
    return shrunk_training(full, train, n_p, n_t)


def run_preset(
    name: str,
    out: Path,
    participants: int | None = None,
    trials: int | None = None,
    executor: str = "serial",
    workers: int = 2,
    scheduler: str | None = None,
    progress: bool = True,
) -> tuple[Path, Path]:
    """Run the study ``name`` (a registered name or a study file's path): ``replay.study.run_study``."""
    return run_study(get_study(name), out, participants, trials, executor, workers, scheduler, progress)
