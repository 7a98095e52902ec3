"""Fitting a scenario's partner model to recorded trials: the first step of "replay, then hand over".

A scenario that can fit its simulated person to recordings names a function in
``Scenario.fit_partner``: given one participant's trials (logs), it returns the estimated
parameters, each an :class:`Estimate` (value, standard error, trials it rests on), and the fit's
quality (residuals, and the prediction of held-out trials). :func:`fit_partner` groups logs by
the participant their metadata names, calls it per participant, and :func:`to_toml` writes the
result as ``replay fit-partner`` does. A log that lacks what a fit needs raises :class:`FitError`,
one line naming the file and the missing stream or event.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from .log import Log


class FitError(ValueError):
    """A log a partner fit cannot use: ``file: problem`` on one line."""

    def __init__(self, source: str | Path, problem: str):
        self.source, self.problem = str(source), problem
        super().__init__(f"{source}: {problem}")


@dataclass(frozen=True)
class Estimate:
    """One fitted parameter: its value, standard error (NaN with one trial) and the trials used."""

    value: float
    se: float
    n: int


@dataclass(frozen=True)
class ParticipantFit:
    """A participant's fitted parameters (name -> estimate) and the fit's quality (name -> value)."""

    participant: str
    trials: int
    params: dict[str, Estimate]
    quality: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class PartnerFit:
    """Every participant's fit of one scenario's partner model."""

    scenario: str
    logs: tuple[str, ...]
    participants: tuple[ParticipantFit, ...]


def mean_estimate(values: Sequence[float]) -> Estimate:
    """The mean of per-trial values, with its standard error (sample sd / √n)."""
    v = [float(x) for x in values if math.isfinite(x)]
    n = len(v)
    if n == 0:
        return Estimate(float("nan"), float("nan"), 0)
    mean = sum(v) / n
    if n == 1:
        return Estimate(mean, float("nan"), 1)
    sd = math.sqrt(sum((x - mean) ** 2 for x in v) / (n - 1))
    return Estimate(mean, sd / math.sqrt(n), n)


def proportion_estimate(hits: int, n: int) -> Estimate:
    """A proportion of ``n`` trials with its binomial standard error."""
    if n == 0:
        return Estimate(float("nan"), float("nan"), 0)
    p = hits / n
    return Estimate(p, math.sqrt(p * (1 - p) / n), n)


def fit_partner(paths: Sequence[str | Path], scenario: str = "") -> PartnerFit:
    """Fit ``scenario``'s partner model (default: the scenario the logs name) to each participant's
    logs among ``paths``."""
    from .readers import open_log
    from .scenarios import get_scenario

    if not paths:
        raise ValueError("fit-partner needs at least one log")
    logs: list[tuple[str, Log]] = [(str(p), open_log(p)) for p in paths]
    names = {str(log.metadata.get("scenario", "")) for _, log in logs}
    name = scenario or (names.pop() if len(names) == 1 else "")
    if not name:
        raise ValueError(
            f"the logs name {len(names)} scenarios ({', '.join(sorted(n or '?' for n in names))}): "
            "choose one with --scenario"
        )
    scen = get_scenario(name)
    fit = scen.fitter()
    if fit is None:
        raise ValueError(f"scenario {scen.name!r} has no partner fit (Scenario.fit_partner)")
    groups: dict[str, list[tuple[str, Log]]] = {}
    for path, log in logs:
        groups.setdefault(str(log.metadata.get("participant", "")), []).append((path, log))
    fits = []
    for participant in sorted(groups, key=lambda p: (len(p), p)):
        params, quality = fit(groups[participant])
        fits.append(ParticipantFit(participant, len(groups[participant]), dict(params), dict(quality)))
    return PartnerFit(scen.name, tuple(Path(p).name for p, _ in logs), tuple(fits))


def _num(x: float) -> str:
    return "nan" if not math.isfinite(x) else repr(float(x))


def to_toml(fit: PartnerFit) -> str:
    """The fit as a TOML file: per participant each parameter's value, standard error and trials,
    and the fit's quality. The same fit gives the same bytes."""
    lines = [
        "# the partner model fitted to recorded trials (replay fit-partner); se: standard error",
        f'scenario = "{fit.scenario}"',
        "logs = [" + ", ".join(f'"{name}"' for name in fit.logs) + "]",
    ]
    for p in fit.participants:
        lines += ["", f'[participant."{p.participant}"]', f"trials = {p.trials}"]
        for name, e in sorted(p.params.items()):
            lines.append(f"{name} = {{ value = {_num(e.value)}, se = {_num(e.se)}, n = {e.n} }}")
        if p.quality:
            lines += ["", f'[participant."{p.participant}".quality]']
            lines += [f"{k} = {_num(v)}" for k, v in sorted(p.quality.items())]
    return "\n".join(lines) + "\n"


def partner_for(path: str | Path, metadata: dict, scenario: str = "") -> dict[str, float]:
    """The fitted parameters (name -> value) of the participant a log's ``metadata`` names, from a
    partner file ``replay fit-partner`` wrote; a file of one participant serves any log. A
    ``FitError`` names the file and the problem (not a partner file, another scenario, no such
    participant)."""
    import tomllib

    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise FitError(path, f"not a readable partner file ({' '.join(str(exc).split())})") from None
    people = data.get("participant")
    if not isinstance(people, dict) or not people:
        raise FitError(path, 'no [participant."<id>"] tables: not a file `replay fit-partner` wrote')
    if scenario and data.get("scenario") not in ("", None, scenario):
        raise FitError(path, f"fitted for scenario {data.get('scenario')!r}, not {scenario!r}")
    who = str(metadata.get("participant", ""))
    if who not in people:
        if len(people) != 1:
            known = ", ".join(sorted(people, key=lambda p: (len(p), p)))
            raise FitError(path, f"no fit for participant {who!r} of the log (fitted: {known})")
        who = next(iter(people))
    params = {}
    for name, v in people[who].items():
        if isinstance(v, dict) and "value" in v:
            params[name] = float(v["value"])
    return params


__all__ = [
    "Estimate",
    "FitError",
    "ParticipantFit",
    "PartnerFit",
    "fit_partner",
    "mean_estimate",
    "partner_for",
    "proportion_estimate",
    "to_toml",
]
