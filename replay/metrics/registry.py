"""Registered metrics: each a pure function of a ``Run`` with a name, unit, family and direction.

Like nuPlan's metrics, every metric is named, documented (its docstring is its definition),
individually tested, and says whether lower or higher is better. A metric returns a float
in its unit, or NaN when the run lacks what it needs (an open-loop log with no robot pose has
no hand–robot distance): NaN means "not applicable", never zero.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from ..run import Run

MetricFn = Callable[[Run], float]


@dataclass(frozen=True)
class Metric:
    name: str
    unit: str
    family: str
    lower_is_better: bool
    fn: MetricFn

    @property
    def definition(self) -> str:
        return " ".join((self.fn.__doc__ or "").split())

    @property
    def direction(self) -> str:
        return "lower is better" if self.lower_is_better else "higher is better"

    def __call__(self, run: Run) -> float:
        return float(self.fn(run))


_METRICS: dict[str, Metric] = {}


def metric(name: str, unit: str, family: str, lower_is_better: bool) -> Callable[[MetricFn], MetricFn]:
    """Decorator: register ``fn`` as metric ``name``."""

    def deco(fn: MetricFn) -> MetricFn:
        if name in _METRICS:
            raise ValueError(f"metric {name!r} is registered twice")
        if not fn.__doc__:
            raise ValueError(f"metric {name!r} needs a docstring: it is the metric's definition")
        _METRICS[name] = Metric(name, unit, family, lower_is_better, fn)
        return fn

    return deco


def metrics(family: str | None = None) -> dict[str, Metric]:
    """Every registered metric (the built-in families are imported on first use)."""
    from . import assembly, comanipulation, cotransport, generic, intent, pick_and_place  # noqa: F401 - on import

    return {k: m for k, m in sorted(_METRICS.items()) if family is None or m.family == family}


def get_metric(name: str) -> Metric:
    known = metrics()
    if name not in known:
        raise ValueError(f"unknown metric {name!r}; known: {', '.join(known)}")
    return known[name]
