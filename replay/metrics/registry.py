"""Registered metrics: each a pure function of a ``Run`` with a name, unit, family and direction.

Like nuPlan's metrics, every metric is named, documented (its docstring is its definition),
individually tested, and says whether lower or higher is better. A metric returns a float
in its unit, or NaN when the run lacks what it needs (an open-loop log with no robot pose has
no hand–robot distance): NaN means "not applicable", never zero.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from ..plugins import PluginError, Registry, call_plugin, is_ours, is_spec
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

    @property
    def builtin(self) -> bool:
        return is_ours(self.fn)

    def __call__(self, run: Run) -> float:
        return float(call_plugin(self.name, "metric", self.fn, run))


def _adapt(name: str, obj: Any) -> Metric:
    if isinstance(obj, Metric):
        return obj
    for m in REGISTRY.items().values():  # a function registered with @metric on import of its module
        if m.fn is obj:
            return m
    raise PluginError(
        f"{name}: a metric spec names a function decorated with @replay.metrics.metric(name, unit, "
        f"family, lower_is_better), or a Metric; not an undecorated {type(obj).__name__}"
    )


REGISTRY: Registry[Metric] = Registry(
    "metrics",
    "metric",
    None,  # ours are entry points too, the generic families' included (pyproject.toml)
    _adapt,
    how_to_add="decorate a function with @replay.metrics.metric and name it as my_metrics.py:fn, load its "
    "module with --plugin, or declare an entry point in the group 'hrc_replay.metrics'",
)


def metric(name: str, unit: str, family: str, lower_is_better: bool) -> Callable[[MetricFn], MetricFn]:
    """Decorator: register ``fn`` as metric ``name`` (its docstring is the definition)."""

    def deco(fn: MetricFn) -> MetricFn:
        if REGISTRY.registered(name):
            raise ValueError(f"metric {name!r} is registered twice")
        if not fn.__doc__:
            raise ValueError(f"metric {name!r} needs a docstring: it is the metric's definition")
        REGISTRY.add(name, Metric(name, unit, family, lower_is_better, fn))
        return fn

    return deco


def metrics(family: str | None = None) -> dict[str, Metric]:
    """Every known metric (the built-in families are imported on first use), or one family's."""
    return {k: m for k, m in REGISTRY.items().items() if family is None or m.family == family}


def get_metric(name: str) -> Metric:
    """A metric by name or spec."""
    return REGISTRY.get(name)


def select_metrics(choice: str | list[str] | tuple[str, ...] | None) -> list[Metric]:
    """The metrics named by ``choice``: metric names, family names or specs, comma-separated or a
    list; None or empty means every known metric. An unknown one lists the names and families."""
    items = [x.strip() for x in (choice.split(",") if isinstance(choice, str) else choice or ()) if x.strip()]
    known = metrics()
    if not items:
        return list(known.values())
    families = sorted({m.family for m in known.values()})
    out: dict[str, Metric] = {}
    for item in items:
        if item in known:
            out[item] = known[item]
        elif item in families:
            out.update({k: m for k, m in known.items() if m.family == item})
        elif is_spec(item):
            m = get_metric(item)
            out[m.name] = m
        else:
            raise PluginError(
                f"unknown metric or family {item!r}; families: {', '.join(families)}; "
                f"metrics: {', '.join(known)}; {REGISTRY.how_to_add}"
            )
    return list(out.values())
