"""Task worlds and synthetic participants; ``synthesize_logs`` makes a study's trials as logs."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

from ..log import Log


@dataclass(frozen=True)
class Scenario:
    """A study's task. ``closed_loop(metadata, seed)`` gives the ``(world, human, scenario)`` that
    re-simulate the participant and trial a log's metadata names, stepped at ``rate_hz`` for at
    most ``max_s`` seconds (None: the scenario has no closed loop)."""

    name: str
    summary: str
    synthesize: Callable[..., Log]  # (participant, trial, seed, condition) -> Log
    closed_loop: Callable[[dict, int], tuple[Any, Any, dict]] | None = None
    rate_hz: float = 100.0
    max_s: float = 30.0


def scenarios() -> dict[str, Scenario]:
    from . import assembly, comanipulation, cotransport, pick_and_place, reaching

    return {
        "assembly": Scenario(
            "assembly",
            "a person and a Kinova JACO2 at four workpieces with precedence constraints (issue #7)",
            assembly.synthesize,
            assembly.closed_loop_setup,
            rate_hz=assembly.CONTROL_HZ,
            max_s=assembly.MAX_S,
        ),
        "comanipulation": Scenario(
            "comanipulation",
            "a human and a UR5 carry a box between parking locations (WH/CD/CP; issue #5)",
            comanipulation.synthesize,
            comanipulation.closed_loop_setup,
            rate_hz=comanipulation.CONTROL_HZ,
            max_s=comanipulation.MAX_S,
        ),
        "cotransport": Scenario(
            "cotransport",
            "a person guides a 1 m tray held by a compliant robot to changing targets by force (issue #8)",
            cotransport.synthesize,
            cotransport.closed_loop_setup,
            rate_hz=cotransport.CONTROL_HZ,
            max_s=cotransport.MAX_S,
        ),
        "pick-and-place": Scenario(
            "pick-and-place",
            "a person and a Panda pick three objects into a shared container; DNF robot (issue #6)",
            pick_and_place.synthesize,
            pick_and_place.closed_loop_setup,
            rate_hz=pick_and_place.RATE_HZ,
            max_s=pick_and_place.MAX_S,
        ),
        "reaching": Scenario(
            "reaching",
            "a hand reaching for one of three objects on a table (minimum jerk)",
            reaching.synthesize,
            reaching.closed_loop_setup,
        ),
    }


def synthesize_logs(
    name: str,
    participants: int = 1,
    trials: int = 1,
    seed: int = 0,
    condition: str = "",
    first_trial: int = 1,
) -> Iterator[Log]:
    """Every (participant, trial) log of scenario ``name``, participants numbered from 1 and
    trials from ``first_trial``."""
    known = scenarios()
    if name not in known:
        raise ValueError(f"unknown scenario {name!r}; known: {', '.join(known)}")
    if participants < 1 or trials < 1:
        raise ValueError("--participants and --trials must be at least 1")
    for p in range(1, participants + 1):
        for t in range(first_trial, first_trial + trials):
            yield known[name].synthesize(participant=p, trial=t, seed=seed, condition=condition)


def closed_loop_for(metadata: dict, seed: int) -> tuple[Scenario, Any, Any, dict]:
    """The scenario of a log's metadata and its re-simulation: ``(scenario, world, human, task)``."""
    name = str(metadata.get("scenario", ""))
    known = scenarios()
    if name not in known or known[name].closed_loop is None:
        with_loop = ", ".join(k for k, v in known.items() if v.closed_loop is not None)
        raise ValueError(
            f"closed loop needs a log of a scenario with a world and a human model ({with_loop}), "
            f"not {name or 'a log without a scenario'!r}"
        )
    scen = known[name]
    world, human, task = scen.closed_loop(dict(metadata), seed)
    return scen, world, human, task
