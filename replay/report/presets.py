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
    #: "latin-square": each participant meets the pipelines in a row of a balanced Latin square
    order: str = ""
    #: "auto" or "rm-anova" (the study's repeated-measures ANOVA with Tukey HSD, whatever the data)
    analysis: str = "auto"
    notes: tuple[str, ...] = ()


COMANIP_MODES = ("comanip-ml", "comanip-rb", "comanip-passive", "comanip-unyielding")
COMANIP_SOURCE = "the co-manipulation study's test phase (20 participants)"
VOTE = 10  # the voting buffer of the classifying modes: 10 predictions (80 ms at 125 Hz)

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
        Preset(
            "comanipulation",
            "co-manipulation conflict resolution: classifiers trained on 8 participants x 32 training "
            "trials, then the four robot modes on 20 participants x 10 testing trials (closed loop)",
            "comanipulation",
            participants=20,
            trials=10,
            pipelines=COMANIP_MODES,
            closed_loop=True,
            condition="test:comanip-passive",
            train="comanipulation",
            train_participants=8,
            train_trials=32,
            params={"comanip-ml": {"vote": VOTE}, "comanip-rb": {"vote": VOTE}},
            order="latin-square",
            analysis="rm-anova",
            references=tuple(
                {"metric": m, "pipeline": p, "published": v, "source": COMANIP_SOURCE}
                for m, values in (
                    ("human_force", (3.93, 3.13, 5.58, 8.11)),
                    ("task_completion_time", (48.78, 51.07, 47.44, 74.53)),
                )
                for p, v in zip(COMANIP_MODES, values, strict=True)
            ),
            findings=(
                {
                    "claim": "the unyielding mode needs the most human force",
                    "metric": "human_force",
                    "pipeline": "comanip-unyielding",
                    "rank": "highest",
                    "source": COMANIP_SOURCE,
                },
                {
                    "claim": "the unyielding mode takes the longest",
                    "metric": "task_completion_time",
                    "pipeline": "comanip-unyielding",
                    "rank": "highest",
                    "source": COMANIP_SOURCE,
                },
                {
                    "claim": "the rule-based mode needs the least human force",
                    "metric": "human_force",
                    "pipeline": "comanip-rb",
                    "rank": "lowest",
                    "source": COMANIP_SOURCE,
                },
                {
                    "claim": "the voting buffer raises the classification accuracy",
                    "metric": "pattern_accuracy",
                    "above_metric": "pattern_accuracy_raw",
                    "pipelines": ["comanip-ml", "comanip-rb"],
                    "source": "the study's classifier evaluation",
                },
                {
                    "claim": "the rule-based model confuses CD with CP more than the ML model does",
                    "metric": "pattern_cd_cp_confusion",
                    "pipeline": "comanip-rb",
                    "above": "comanip-ml",
                    "source": "the study's classifier evaluation",
                },
            ),
            notes=(
                "Modes are run in a balanced Latin-square order per participant, as in the study; our "
                "synthetic participants neither learn nor tire, so the order cannot change their results.",
                "The study's robot modes met real people; here a human model with per-participant "
                "reaction delay, arm impedance, force limits and noise takes their place.",
            ),
        ),
    )
}


def latin_square(k: int) -> list[list[int]]:
    """A balanced Latin square (Williams design) of ``k`` conditions: row r is the order of the
    participants r, r + k, ...; for even ``k`` every condition follows every other once."""
    first, lo, hi = [0], 1, k - 1
    while len(first) < k:
        first.append(lo)
        lo += 1
        if len(first) < k:
            first.append(hi)
            hi -= 1
    return [[(c + r) % k for c in first] for r in range(k)]


def _shrunk_training(preset: Preset, n_p: int, n_t: int) -> tuple[int, int]:
    """The training design scaled with the test design: participants in proportion (at least 2),
    and every training scenario at least once when the trials were cut."""
    if (n_p, n_t) == (preset.participants, preset.trials):
        return preset.train_participants, preset.train_trials
    tp = max(2, -(-preset.train_participants * n_p // preset.participants))
    tt = preset.train_trials if n_t == preset.trials else max(16, preset.train_trials * n_t // preset.trials)
    return min(tp, preset.train_participants), min(tt, preset.train_trials)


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
    """Synthesise the preset's participants and trials, train what it trains, compare its
    pipelines, write the report."""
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
    params = {k: dict(v) for k, v in preset.params.items()}
    design_extra: dict = {}
    if preset.train:
        from .training import TRAINING

        tp, tt = _shrunk_training(preset, n_p, n_t)
        trained, design_extra = TRAINING[preset.train](out / "train", tp, tt, progress)
        for pipe, extra in trained.items():
            params.setdefault(pipe, {}).update(extra)
    logs_dir = out / "logs"
    logs = []
    for log in synthesize_logs(preset.scenario, n_p, n_t, seed=0, condition=preset.condition):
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
        "findings": list(preset.findings),
        "analysis": preset.analysis,
        "notes": list(preset.notes),
        **design_extra,
    }
    if preset.order == "latin-square":
        rows = latin_square(len(preset.pipelines))
        design["condition_order"] = {
            str(p): [preset.pipelines[i] for i in rows[(p - 1) % len(rows)]] for p in range(1, n_p + 1)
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
        params=params,
    )
