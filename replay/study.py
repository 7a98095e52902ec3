"""Study files: a whole comparison design in one TOML file, for ``replay compare --study``.

A study file names the scenario, the trials (synthesised from the scenario, or a user's own logs
through ``[logs]``), the pipelines with their parameters, seeds, the loop, the metrics, the
analysis and the published figures and findings to check. Our own studies are study files too
(``replay/studies/<study>/*.toml``), found by name through the entry-point group
``hrc_replay.studies`` like any user's; a path to a ``.toml`` file works wherever a study is named.

The keys (docs/study-files.md). Required: ``name``, ``[[pipelines]]`` and, for synthesised
trials, ``scenario``, ``participants`` and ``trials``::

    name, summary, scenario          # scenario: a registered name or a spec
    loop = "open" | "closed"
    participants, trials, first_trial, condition, order   # synthesised trials only
    seeds                            # seeds 0..N-1 per (log, pipeline)
    metrics = [names, families or specs]                   # default: every metric
    notes = ["...", ...]
    [logs] glob, mapping             # the user's logs instead of synthesised trials
    [[pipelines]] name, params       # params: a table passed to the pipeline's factory
    [analysis] kind, unit, [analysis.mixed_model] title, factor, metrics
    [sensitivity] participants, trials, partner = {knob = [values, ...]}
    [hand_over] partner, from_s, recorded_pipeline        # loop = "closed" only
    [training] step, participants, trials
    [[references]] metric, pipeline, published, source
    [[findings]] claim, metric, pipeline, rank | above | below | above_metric, pipelines,
                 significant, source

Paths (the logs' glob, the mapping, ``file.py:attr`` specs) are relative to the study file's
folder. A mistake is one line naming the file, the key and the problem (:class:`StudyError`);
an unknown key is a mistake, so that a typo is never silently ignored. Running one is
``replay.study_run.run_study``.
"""

from __future__ import annotations

import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from .plugins import PluginError, PluginFailure, Registry, is_spec

LOOPS = ("open", "closed")
ORDERS = ("", "latin-square", "random")
ANALYSES = ("auto", "rm-anova", "rm-anova-hf", "anova-oneway")
#: what the paired tests compare: participants' means (or logs, for one person), or trial rows
UNITS = ("participant", "trial")
RANKS = ("highest", "lowest")
#: keys that describe synthesised trials: meaningless for a study of the user's own logs
SYNTHESIS_KEYS = ("participants", "trials", "first_trial", "condition", "order")


class StudyError(ValueError):
    """A study file that is not a valid design: one line naming the file, the key and the problem."""

    def __init__(self, source: str | Path, key: str, problem: str):
        self.source, self.key, self.problem = str(source), key, problem
        super().__init__(f"{source}: {key}: {problem}" if key else f"{source}: {problem}")


@dataclass(frozen=True)
class PipelineChoice:
    """One compared pipeline: a registered name or a spec, and the parameters its factory gets."""

    name: str
    params: dict[str, Any] = field(default_factory=dict)


class TrainingStep(Protocol):
    """A study's step before the comparison (named by spec in ``[training] step``): it trains on
    ``participants`` x ``trials`` trials it makes itself, writes everything under ``out`` (the study's
    ``train/`` folder), and returns each pipeline's extra parameters (the trained models' paths) and
    what the design records (a ``"sections"`` list of ``{"title", "file"}`` puts its tables in the
    report)."""

    def __call__(
        self, out: Path, participants: int, trials: int, progress: bool = True
    ) -> tuple[dict[str, dict[str, Any]], dict[str, Any]]: ...


@dataclass(frozen=True)
class Training:
    """A step run before the comparison: ``step(out, participants, trials, progress)`` returns the
    pipelines' extra parameters (trained models) and what the design records
    (``replay.studies.comanipulation.training``)."""

    step: str
    participants: int
    trials: int


@dataclass(frozen=True)
class Sensitivity:
    """The findings re-checked across a grid of simulated-partner settings: every combination of
    ``partner``'s values (knob -> values, the scenario's ``partner`` knobs) is one setting, run at
    ``participants`` x ``trials`` (0: the study's own design)."""

    partner: tuple[tuple[str, tuple[float, ...]], ...]
    participants: int = 0
    trials: int = 0

    def settings(self) -> list[dict[str, float]]:
        """Every combination, the first knob varying slowest, in the file's order."""
        import itertools

        names = [k for k, _ in self.partner]
        return [
            dict(zip(names, combo, strict=True)) for combo in itertools.product(*(v for _, v in self.partner))
        ]


@dataclass(frozen=True)
class HandOverSpec:
    """A closed loop that replays each log for ``from_s`` seconds and then hands over to the person
    fitted in ``partner`` (a ``replay fit-partner`` file, relative to the study file; "" for the
    scenario's own simulated one); ``recorded_pipeline``, the controller that drove the recorded
    robot, gives the report its replay fidelity."""

    partner: str = ""
    from_s: float = 0.0
    recorded_pipeline: str = ""


@dataclass(frozen=True)
class Logs:
    """The user's own logs: a glob and the mapping that reads them (both as written in the file)."""

    glob: str
    mapping: str = ""


@dataclass(frozen=True)
class Study:
    """A study file's design, as written (paths relative to ``source``'s folder)."""

    name: str
    pipelines: tuple[PipelineChoice, ...]
    summary: str = ""
    scenario: str = ""
    loop: str = "open"
    participants: int = 0
    trials: int = 0
    first_trial: int = 1
    condition: str = ""
    seeds: int = 1
    order: str = ""
    logs: Logs | None = None
    metrics: tuple[str, ...] = ()
    analysis: str = "auto"
    unit: str = "participant"
    mixed_model: dict[str, Any] = field(default_factory=dict)
    training: Training | None = None
    references: tuple[dict[str, Any], ...] = ()
    findings: tuple[dict[str, Any], ...] = ()
    notes: tuple[str, ...] = ()
    sensitivity: Sensitivity | None = None
    hand_over: HandOverSpec | None = None
    #: the file it was read from (not part of the design: a copy elsewhere is the same study)
    source: Path | None = field(default=None, compare=False)

    @property
    def folder(self) -> Path:
        return self.source.parent if self.source is not None else Path.cwd()

    @property
    def closed_loop(self) -> bool:
        return self.loop == "closed"

    def spec(self, text: str) -> str:
        """``text`` with a ``file.py:attr`` spec's relative path taken from the study's folder."""
        if is_spec(text) and text.split(":", 1)[0].endswith(".py"):
            target, attr = text.rsplit(":", 1)
            if not Path(target).expanduser().is_absolute():
                return f"{(self.folder / target).resolve()}:{attr}"
        return text

    def pipeline_names(self) -> list[str]:
        """The pipelines as passed to the comparison (specs' paths resolved)."""
        return [self.spec(p.name) for p in self.pipelines]

    def params(self) -> dict[str, dict[str, Any]]:
        """Each pipeline's fixed parameters, keyed as :meth:`pipeline_names` (only those with any)."""
        return {self.spec(p.name): dict(p.params) for p in self.pipelines if p.params}

    def describe(self) -> str:
        """One line for ``replay presets``."""
        if self.logs is not None:
            size = f"logs {self.logs.glob}"
        else:
            size = f"{self.participants} participants x {self.trials} trials"
        names = ", ".join(p.name for p in self.pipelines)
        return f"{self.name}: {self.summary}; {size}, {names}, {self.loop} loop"


# --- reading and checking -------------------------------------------------------------------------


class _Checker:
    """Typed access to a table of a study file; every error names the file and the key."""

    def __init__(self, source: str, table: dict[str, Any], where: str, allowed: Sequence[str]):
        self.source, self.table, self.where = source, table, where
        unknown = [k for k in table if k not in allowed]
        if unknown:
            raise StudyError(source, self.key(unknown[0]), f"unknown key (allowed: {', '.join(allowed)})")

    def key(self, k: str) -> str:
        return f"{self.where}.{k}" if self.where else k

    def fail(self, k: str, problem: str) -> StudyError:
        return StudyError(self.source, self.key(k), problem)

    def get(self, k: str, kind: type | tuple[type, ...], default: Any = None, required: bool = False) -> Any:
        if k not in self.table:
            if required:
                raise self.fail(k, "missing")
            return default
        v = self.table[k]
        kinds = kind if isinstance(kind, tuple) else (kind,)
        if (isinstance(v, bool) and bool not in kinds) or not isinstance(v, kinds):  # TOML's true is no int
            names = " or ".join(_TOML_NAMES.get(t, t.__name__) for t in kinds)
            raise self.fail(k, f"must be {names}, not {_toml_name(v)}")
        return v

    def text(self, k: str, default: str = "", required: bool = False, choices: Sequence[str] = ()) -> str:
        v = self.get(k, str, default, required)
        if choices and v not in choices:
            raise self.fail(k, f"must be one of {', '.join(repr(c) for c in choices)}, not {v!r}")
        return v

    def count(self, k: str, default: int = 0, required: bool = False, least: int = 1) -> int:
        v = self.get(k, int, default, required)
        if k in self.table and v < least:
            raise self.fail(k, f"must be at least {least}, not {v}")
        return v

    def texts(self, k: str) -> tuple[str, ...]:
        v = self.get(k, list, [])
        for i, x in enumerate(v):
            if not isinstance(x, str):
                raise self.fail(f"{k}[{i + 1}]", f"must be a string, not {_toml_name(x)}")
        return tuple(v)

    def tables(self, k: str) -> list[dict[str, Any]]:
        v = self.get(k, list, [])
        for i, x in enumerate(v):
            if not isinstance(x, dict):
                raise self.fail(f"{k}[{i + 1}]", f"must be a table ([[{k}]]), not {_toml_name(x)}")
        return v


_TOML_NAMES = {str: "a string", int: "an integer", float: "a number", bool: "true or false"}
_TOML_NAMES.update({list: "an array", dict: "a table"})


def _toml_name(v: Any) -> str:
    return next((n for t, n in _TOML_NAMES.items() if type(v) is t), type(v).__name__)


TOP_KEYS = (
    "name", "summary", "scenario", "loop", "participants", "trials", "first_trial", "condition",
    "seeds", "order", "logs", "pipelines", "metrics", "analysis", "training", "references",
    "findings", "notes", "sensitivity", "hand_over",
)  # fmt: skip
FINDING_KEYS = (
    "claim", "metric", "pipeline", "rank", "above", "below", "above_metric", "pipelines",
    "pooled", "significant", "source",
)  # fmt: skip


def load_study(path: str | Path) -> Study:
    """Read and check a study file."""
    p = Path(path).expanduser()
    if not p.is_file():
        raise StudyError(path, "", "no such study file")
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise StudyError(path, "", f"not valid TOML: {exc}") from None
    return study_from_dict(data, str(path), p.resolve())


def study_from_dict(data: dict[str, Any], source: str = "<study>", path: Path | None = None) -> Study:
    """A :class:`Study` from a study file's parsed TOML; ``source`` names it in errors."""
    top = _Checker(source, data, "", TOP_KEYS)
    logs = _logs(source, top.get("logs", dict))
    if logs is not None:
        given = [k for k in SYNTHESIS_KEYS if k in data]
        if given:
            raise top.fail(given[0], "describes synthesised trials; this study reads [logs] (remove it)")
    scenario = top.text("scenario", required=logs is None)
    training = top.get("training", dict)
    name = top.text("name", required=True)
    if not name.strip():
        raise top.fail("name", "is empty")
    return Study(
        name=name,
        summary=top.text("summary"),
        scenario=scenario,
        loop=top.text("loop", "open", choices=LOOPS),
        participants=top.count("participants", required=logs is None),
        trials=top.count("trials", required=logs is None),
        first_trial=top.count("first_trial", 1),
        condition=top.text("condition"),
        seeds=top.count("seeds", 1),
        order=top.text("order", choices=ORDERS),
        logs=logs,
        pipelines=_pipelines(source, top.tables("pipelines")),
        metrics=top.texts("metrics"),
        **_analysis(source, top.get("analysis", dict, {})),
        training=None if training is None else _training(source, training),
        references=tuple(_reference(source, i, r) for i, r in enumerate(top.tables("references"), 1)),
        findings=tuple(_finding(source, i, f) for i, f in enumerate(top.tables("findings"), 1)),
        notes=top.texts("notes"),
        sensitivity=_sensitivity(source, top.get("sensitivity", dict), logs is not None, "findings" in data),
        hand_over=_hand_over(source, top.get("hand_over", dict), data.get("loop", "open")),
        source=path,
    )


def _hand_over(source: str, table: dict[str, Any] | None, loop: str) -> HandOverSpec | None:
    if table is None:
        return None
    c = _Checker(source, table, "hand_over", ("partner", "from_s", "recorded_pipeline"))
    if loop != "closed":
        raise StudyError(source, "hand_over", 'continues logs in closed loop: it needs loop = "closed"')
    from_s = c.get("from_s", (int, float), 0.0)
    if from_s < 0:
        raise c.fail("from_s", f"must be 0 or more seconds, not {from_s}")
    return HandOverSpec(c.text("partner"), float(from_s), c.text("recorded_pipeline"))


def _logs(source: str, table: dict[str, Any] | None) -> Logs | None:
    if table is None:
        return None
    c = _Checker(source, table, "logs", ("glob", "mapping"))
    return Logs(c.text("glob", required=True), c.text("mapping"))


def _pipelines(source: str, tables: list[dict[str, Any]]) -> tuple[PipelineChoice, ...]:
    if not tables:
        raise StudyError(source, "pipelines", "missing: name at least one [[pipelines]] with a name")
    out: list[PipelineChoice] = []
    for i, t in enumerate(tables, 1):
        c = _Checker(source, t, f"pipelines[{i}]", ("name", "params"))
        name = c.text("name", required=True).strip()
        if not name:
            raise c.fail("name", "is empty")
        if any(p.name == name for p in out):
            raise c.fail("name", f"{name!r} is listed twice")
        out.append(PipelineChoice(name, dict(c.get("params", dict, {}))))
    return tuple(out)


def _analysis(source: str, table: dict[str, Any]) -> dict[str, Any]:
    c = _Checker(source, table, "analysis", ("kind", "unit", "mixed_model"))
    mixed = c.get("mixed_model", dict, {})
    if mixed:
        m = _Checker(source, mixed, "analysis.mixed_model", ("title", "metrics", "factor"))
        m.text("title")
        m.text("factor")
        metrics = m.get("metrics", dict, required=True)
        bad = next((k for k, v in metrics.items() if not isinstance(v, str)), None)
        if bad is not None:
            raise m.fail(f"metrics.{bad}", "must be a metric's name (a string)")
    return {
        "analysis": c.text("kind", "auto", choices=ANALYSES),
        "unit": c.text("unit", "participant", choices=UNITS),
        "mixed_model": dict(mixed),
    }


def _sensitivity(
    source: str, table: dict[str, Any] | None, own_logs: bool, has_findings: bool
) -> Sensitivity | None:
    if table is None:
        return None
    c = _Checker(source, table, "sensitivity", ("participants", "trials", "partner"))
    if own_logs:
        raise c.fail("partner", "varies simulated partners; this study reads its own logs [logs]")
    if not has_findings:
        raise c.fail("partner", "re-checks the study's [[findings]], and it has none")
    grid = c.get("partner", dict, required=True)
    if not grid:
        raise c.fail("partner", "is empty: name at least one knob and its values")
    knobs = []
    for k, values in grid.items():
        if not isinstance(values, list) or not values:
            raise c.fail(f"partner.{k}", "must be a non-empty array of numbers")
        for i, v in enumerate(values):
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise c.fail(f"partner.{k}[{i + 1}]", f"must be a number, not {_toml_name(v)}")
        if len(set(values)) != len(values):
            raise c.fail(f"partner.{k}", "lists a value twice")
        knobs.append((k, tuple(float(v) for v in values)))
    return Sensitivity(tuple(knobs), c.count("participants", 0), c.count("trials", 0))


def _training(source: str, table: dict[str, Any]) -> Training:
    c = _Checker(source, table, "training", ("step", "participants", "trials"))
    step = c.text("step", required=True)
    if not is_spec(step):
        raise c.fail("step", f"{step!r} is not a spec: write package.module:function or file.py:function")
    return Training(step, c.count("participants", required=True), c.count("trials", required=True))


def _reference(source: str, i: int, table: dict[str, Any]) -> dict[str, Any]:
    c = _Checker(source, table, f"references[{i}]", ("metric", "pipeline", "published", "source"))
    c.text("metric", required=True)
    c.text("pipeline", required=True)
    c.get("published", (int, float), required=True)
    c.text("source")
    return dict(table)


def _finding(source: str, i: int, table: dict[str, Any]) -> dict[str, Any]:
    """A published finding in one of the forms ``replay.report.findings`` checks."""
    c = _Checker(source, table, f"findings[{i}]", FINDING_KEYS)
    c.text("claim", required=True)
    c.text("metric", required=True)
    forms = [k for k in ("rank", "above", "below", "above_metric", "significant") if k in table]
    if len(forms) != 1:
        raise c.fail("claim", "needs exactly one of rank, above, below, above_metric or significant")
    if forms[0] in ("rank", "above", "below"):
        c.text("pipeline", required=True)
        c.text(forms[0], choices=RANKS if forms[0] == "rank" else ())
    elif forms[0] == "above_metric":
        c.text("above_metric")
        if not c.texts("pipelines"):
            raise c.fail("pipelines", "missing: the pipelines whose two metrics are compared")
        c.get("pooled", bool)
    else:
        c.get("significant", bool)
    c.text("source")
    return dict(table)


# --- the registry: our studies and the user's, by name ---------------------------------------------


@dataclass(frozen=True)
class StudyFile:
    """A study file inside a package, named by an entry point of ``hrc_replay.studies``:
    ``baselines = StudyFile(Path(__file__).with_name("baselines.toml"))``. Read when the study is
    asked for, not when the package is imported."""

    path: Path

    def __call__(self) -> Study:
        return load_study(self.path)


def _adapt(name: str, obj: Any) -> Study:
    """An entry point or spec names a :class:`Study`, a :class:`StudyFile`, or a function of no
    arguments that returns a study or a study file's path; a study found by name must carry that
    name."""
    if callable(obj) and not isinstance(obj, Study):
        try:
            obj = obj()
        except (StudyError, PluginError):
            raise  # a bad study file is bad input, not a bug in the plugin's code
        except Exception as exc:
            raise PluginFailure(name, "study", exc) from exc
    if isinstance(obj, str | Path):
        obj = load_study(obj)
    if not isinstance(obj, Study):
        what = type(obj).__name__
        raise PluginError(f"{name}: a study names a replay.study.Study or a StudyFile, not a {what}")
    if not is_spec(name) and obj.name != name:
        raise PluginError(f"study {name!r}: its file names it {obj.name!r}")
    return obj


REGISTRY: Registry[Study] = Registry(
    "studies",
    "study",
    None,  # ours are entry points too (pyproject.toml), found exactly as a user's
    _adapt,
    how_to_add="name a study file (path/to/study.toml), or declare an entry point in the group "
    "'hrc_replay.studies' naming a replay.study.StudyFile (see docs/study-files.md)",
)


def register_study(study: Study) -> Study:
    """Register a study under its name (for a module loaded with ``--plugin``)."""
    return REGISTRY.add(study.name, study)


def studies() -> dict[str, Study]:
    """Every known study by name."""
    return REGISTRY.items()


def get_study(study: str | Path | Study) -> Study:
    """A study by name, spec, or the path of a ``.toml`` study file."""
    if isinstance(study, Study):
        return study
    text = str(study).strip()
    if isinstance(study, Path) or text.endswith(".toml"):
        return load_study(text)
    return REGISTRY.get(text)


def study_text(study: str | Path | Study) -> str:
    """A study's file as written, for a user to start from a copy (``replay presets --show``)."""
    s = get_study(study)
    if s.source is None or not s.source.is_file():
        raise PluginError(f"study {s.name!r} was not read from a file; there is no file to show")
    return s.source.read_text(encoding="utf-8")


__all__ = [
    "Logs",
    "PipelineChoice",
    "REGISTRY",
    "Study",
    "StudyError",
    "StudyFile",
    "Training",
    "TrainingStep",
    "get_study",
    "load_study",
    "register_study",
    "studies",
    "study_from_dict",
    "study_text",
]
