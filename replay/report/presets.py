"""Study presets for ``replay compare --preset``: a whole design in one name.

A preset names its scenario, the size of its design (participants, trials), the pipelines
it compares, its seeds, and the published figures to show beside ours. ``--participants``
and ``--trials`` shrink it for a quick look; the report then says it was shrunk. Each study
adds its own preset here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ..readers.writers import write_log
from ..scenarios import synthesize_logs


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


PRESETS: dict[str, Preset] = {
    p.name: p
    for p in (
        Preset(
            "reaching-baselines",
            "the two baseline pipelines on synthetic reaching trials (open loop)",
            "reaching",
            participants=8,
            trials=5,
            pipelines=("nearest-goal", "complementary-goal"),
        ),
        Preset(
            "reaching-baselines-closed",
            "the two baselines re-simulated in the reaching world (closed loop)",
            "reaching",
            participants=8,
            trials=3,
            pipelines=("nearest-goal", "complementary-goal"),
            closed_loop=True,
        ),
    )
}


def run_preset(
    name: str,
    out: Path,
    participants: int | None = None,
    trials: int | None = None,
    executor: str = "serial",
    workers: int = 2,
    scheduler: str | None = None,
    progress: bool = True,
):
    """Synthesise the preset's participants and trials, compare its pipelines, write the report."""
    from .compare import run_comparison

    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; known: {', '.join(PRESETS)}")
    preset = PRESETS[name]
    n_p = participants or preset.participants
    n_t = trials or preset.trials
    if n_p > preset.participants or n_t > preset.trials:
        raise ValueError(
            f"preset {name} has {preset.participants} participants and {preset.trials} trials; "
            "--participants/--trials can only shrink it"
        )
    logs_dir = out / "logs"
    logs = []
    for log in synthesize_logs(preset.scenario, n_p, n_t, seed=0):
        path = logs_dir / f"{log.metadata['log_id']}.mcap"
        write_log(log, path, "mcap")
        logs.append(path)
    shrunk = (n_p, n_t) != (preset.participants, preset.trials)
    design = {
        "preset": name,
        "scenario": preset.scenario,
        "shrunk": (
            f"yes: {n_p} of {preset.participants} participants, {n_t} of {preset.trials} trials"
            if shrunk
            else "no"
        ),
        "references": list(preset.references),
    }
    return run_comparison(
        logs,
        preset.pipelines,
        out,
        seeds=preset.seeds,
        closed_loop=preset.closed_loop,
        executor=executor,
        workers=workers,
        scheduler=scheduler,
        design=design,
        progress=progress,
    )
