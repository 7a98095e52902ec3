"""Task worlds and synthetic participants; ``synthesize_logs`` makes a study's trials as logs."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

from .log import Log

if TYPE_CHECKING:
    from .engine import HumanModel, World
    from .handover import HandOverSetup
from .plugins import PluginError, Registry, call_plugin, is_ours


class Synthesize(Protocol):
    """A scenario's trial as a log: the same arguments give the same log, bit for bit.

    A scenario that declares partner knobs (``Scenario.partner``) also takes ``partner=``: a dict
    of knob name to value (multipliers of the population's values, 1.0 the default), one setting of
    a study's sensitivity grid; it stores a non-empty setting as the log's ``metadata["partner"]``,
    so that its closed loop re-simulates the same partner. Without knobs it is never passed."""

    def __call__(self, participant: int = 1, trial: int = 1, seed: int = 0, condition: str = "") -> Log: ...


class ClosedLoopSetup(Protocol):
    """The world, human model and task description that re-simulate the participant and trial a
    log's metadata names, seeded by ``seed``."""

    def __call__(self, metadata: dict, seed: int) -> tuple[World[Any, Any], HumanModel[Any], dict]: ...


#: a partner fit: one participant's trials ``[(path, log), ...]`` -> (parameters, quality)
PartnerFitter = Callable[[list[tuple[str, Log]]], tuple[dict[str, Any], dict[str, float]]]


@dataclass(frozen=True)
class Scenario:
    """A study's task. ``closed_loop(metadata, seed)`` gives the ``(world, human, scenario)`` that
    re-simulate the participant and trial a log's metadata names, stepped at ``rate_hz`` for at
    most ``max_s`` seconds (None: the scenario has no closed loop)."""

    name: str
    summary: str
    synthesize: Synthesize
    closed_loop: ClosedLoopSetup | None = None
    rate_hz: float = 100.0
    max_s: float = 30.0
    #: a recording of the study's own station, read through a mapping, in the scenario's canonical
    #: streams; None for a log that is not one (``replay.prepare.prepare_log`` tries every scenario)
    from_recording: Callable[[Log], Log | None] | None = None
    #: the simulated partner's knobs a study's ``[sensitivity]`` grid may set: knob name -> what it
    #: scales, its unit and its source (one line); ``synthesize(..., partner={knob: value})``
    partner: dict[str, str] = field(default_factory=dict)
    #: one participant's recorded trials ``[(path, log), ...]`` -> the partner model's parameters
    #: (name -> ``replay.partner_fit.Estimate``) and the fit's quality (name -> value); None: the
    #: scenario cannot fit its person to recordings (``replay fit-partner``). A function, or its spec
    #: (``package.module:fit``), imported when first used: a study's fit may then import the study's
    #: own scenario module without a cycle, as a study file's training step does
    fit_partner: PartnerFitter | str | None = None
    #: a recording's world and person at a tick, to continue it in closed loop
    #: (``replay.handover.HandOverSetup``: ``replay run --closed-loop --from S``), or its spec;
    #: None: not offered
    hand_over: HandOverSetup | str | None = None
    #: replay fidelity: the world streams a re-simulation is compared with the recording on, each
    #: with how many leading columns (3: a position in m, or a force in N) -> ``replay fidelity``
    fidelity: dict[str, int] = field(default_factory=dict)
    #: the controller (pipeline name) that drove the robot in the scenario's synthesised logs, or a
    #: function of a log's metadata that names it (its condition, say): what ``replay fidelity``
    #: re-simulates them with unless told otherwise ("" where none is known)
    recorded_pipeline: str | Callable[[dict], str] = ""

    def fitter(self) -> PartnerFitter | None:
        """``fit_partner`` as a function (a spec imported), or None."""
        return _hook(self.fit_partner)

    def hand_over_setup(self) -> HandOverSetup | None:
        """``hand_over`` as a function (a spec imported), or None."""
        return _hook(self.hand_over)

    def recorded_pipeline_for(self, metadata: dict) -> str:
        """The controller that drove the robot of a log with ``metadata`` ("" where unknown)."""
        rp = self.recorded_pipeline
        return str(rp(dict(metadata)) or "") if callable(rp) else rp

    @property
    def builtin(self) -> bool:
        return is_ours(self.synthesize)


def _hook(hook: Any) -> Any:
    """A scenario's hook: the function itself, or the one its spec names (imported once)."""
    if isinstance(hook, str):
        from .plugins import load_spec

        return load_spec(hook)
    return hook


def _adapt(name: str, obj: Any) -> Scenario:
    """A spec names a ``Scenario``, or a function of no arguments that returns one."""
    if callable(obj) and not isinstance(obj, Scenario):
        obj = call_plugin(name, "scenario", obj)
    if not isinstance(obj, Scenario):
        raise PluginError(
            f"{name}: a scenario spec names a replay.scenarios.Scenario, not a {type(obj).__name__}"
        )
    if obj.name != name and not REGISTRY.registered(obj.name):
        REGISTRY.add(obj.name, obj)  # its logs name it by its own name: found again by that
    return obj


REGISTRY: Registry[Scenario] = Registry(
    "scenarios",
    "scenario",
    None,  # ours are entry points too (pyproject.toml), as an outside package's would be
    _adapt,
    how_to_add="name a Scenario as my_task.py:scenario or package.module:scenario, register one with "
    "replay.scenarios.register_scenario in a --plugin module, or declare an entry point in the group "
    "'hrc_replay.scenarios' (see docs/extending.md)",
)


def register_scenario(scenario: Scenario) -> Scenario:
    """Register a user's scenario under its name (for a module loaded with ``--plugin``)."""
    return REGISTRY.add(scenario.name, scenario)


def scenarios() -> dict[str, Scenario]:
    """Every known scenario by name."""
    return REGISTRY.items()


def get_scenario(name: str) -> Scenario:
    """A scenario by name or spec."""
    return REGISTRY.get(name)


def synthesize_logs(
    name: str,
    participants: int = 1,
    trials: int = 1,
    seed: int = 0,
    condition: str = "",
    first_trial: int = 1,
    partner: dict[str, float] | None = None,
) -> Iterator[Log]:
    """Every (participant, trial) log of scenario ``name``, participants numbered from 1 and
    trials from ``first_trial``; ``partner`` sets the simulated partner's knobs (see
    :func:`check_partner`)."""
    scen = get_scenario(name)
    if participants < 1 or trials < 1:
        raise ValueError("--participants and --trials must be at least 1")
    extra = {"partner": dict(check_partner(scen, partner))} if partner else {}
    for p in range(1, participants + 1):
        for t in range(first_trial, first_trial + trials):
            yield scen.synthesize(participant=p, trial=t, seed=seed, condition=condition, **extra)


def check_partner(scen: Scenario, partner: dict[str, float] | None) -> dict[str, float]:
    """``partner`` checked against the scenario's knobs: a ``ValueError`` names an unknown knob and
    the known ones."""
    partner = dict(partner or {})
    unknown = [k for k in partner if k not in scen.partner]
    if unknown:
        known = ", ".join(sorted(scen.partner)) or "none: its synthesize takes no partner settings"
        raise ValueError(f"scenario {scen.name!r} has no partner knob {unknown[0]!r} (its knobs: {known})")
    return partner


def closed_loop_for(metadata: dict, seed: int, scenario: str = "") -> tuple[Scenario, Any, Any, dict]:
    """The scenario of a log's metadata (or ``scenario``, a name or spec, where given) and its
    re-simulation: ``(scenario, world, human, task)``."""
    name = scenario or str(metadata.get("scenario", ""))
    scen = get_scenario(name) if scenario else scenarios().get(name)
    if scen is None or scen.closed_loop is None:
        with_loop = ", ".join(k for k, v in scenarios().items() if v.closed_loop is not None)
        raise ValueError(
            f"closed loop needs a log of a scenario with a world and a human model ({with_loop}), "
            f"not {name or 'a log without a scenario'!r}"
        )
    world, human, task = call_plugin(name, "scenario", scen.closed_loop, dict(metadata), seed)
    return scen, world, human, task
