"""One way to prepare a log for replay: read it (with its mapping), adopt a recorded station's
streams, and find the tick rate.

``run``, ``compare``, ``view``, ``features`` and ``label serve`` all go through
:func:`prepare_log`, so a log replayed by any of them is the same log at the same rate.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .log import Log

#: the tick rate of a log whose metadata names no known scenario (Hz)
DEFAULT_RATE_HZ = 100.0


@dataclass(frozen=True)
class Prepared:
    """A log ready for replay: ``rate_hz`` is its scenario's control rate (Hz) unless one was
    given; ``scenario`` is the scenario's name ('' when the log names none that is known)."""

    log: Log
    rate_hz: float
    scenario: str


def adopt_recording(log: Log) -> Log:
    """``log`` in a scenario's canonical streams where it is a recording of that scenario's own
    station (each scenario's ``from_recording`` hook is asked, in name order); else unchanged."""
    from .scenarios import scenarios

    for scen in scenarios().values():
        if scen.from_recording is not None:
            adopted = scen.from_recording(log)
            if adopted is not None:
                return adopted
    return log


def scenario_rate(log: Log) -> float:
    """The control rate (Hz) of the scenario the log's metadata names, else ``DEFAULT_RATE_HZ``."""
    from .scenarios import scenarios

    known = scenarios().get(str(log.metadata.get("scenario", "")))
    return known.rate_hz if known is not None else DEFAULT_RATE_HZ


def prepare_log(
    path: str | Path,
    mapping: str | Path | None = None,
    rate_hz: float | None = None,
    salvage: bool = False,
) -> Prepared:
    """Read ``path`` (through ``mapping``, a TOML file), adopt a recorded station, and take the tick
    rate: ``rate_hz`` when given, else the scenario's control rate."""
    from .readers import open_log

    log = adopt_recording(open_log(path, mapping=mapping or None, salvage=salvage))
    rate = float(rate_hz) if rate_hz else scenario_rate(log)
    return Prepared(log, rate, str(log.metadata.get("scenario", "")))
