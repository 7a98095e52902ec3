"""Task worlds and synthetic participants; ``synthesize_logs`` makes a study's trials as logs."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

from ..log import Log


@dataclass(frozen=True)
class Scenario:
    name: str
    summary: str
    synthesize: Callable[..., Log]  # (participant, trial, seed, condition) -> Log


def scenarios() -> dict[str, Scenario]:
    from . import reaching

    return {
        "reaching": Scenario(
            "reaching",
            "a hand reaching for one of three objects on a table (minimum jerk)",
            reaching.synthesize,
        ),
    }


def synthesize_logs(
    name: str, participants: int = 1, trials: int = 1, seed: int = 0, condition: str = ""
) -> Iterator[Log]:
    """Every (participant, trial) log of scenario ``name``, participants numbered from 1."""
    known = scenarios()
    if name not in known:
        raise ValueError(f"unknown scenario {name!r}; known: {', '.join(known)}")
    if participants < 1 or trials < 1:
        raise ValueError("--participants and --trials must be at least 1")
    for p in range(1, participants + 1):
        for t in range(1, trials + 1):
            yield known[name].synthesize(participant=p, trial=t, seed=seed, condition=condition)
