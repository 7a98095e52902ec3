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
    #: "latin-square": each participant meets the pipelines in a row of a balanced Latin square;
    #: "random": in an order drawn per participant (seeded, so the design is reproducible)
    order: str = ""
    #: "auto" or "rm-anova" (the study's repeated-measures ANOVA with Tukey HSD, whatever the data),
    #: or "anova-oneway" (the study's one-way ANOVA, with the paired test beside it)
    analysis: str = "auto"
    notes: tuple[str, ...] = ()
    #: a linear mixed model over several metrics (``replay.report.mixed``), e.g. idle time by agent
    mixed_model: dict = field(default_factory=dict)
    #: the number of the first compared trial (co-transport's plans are 101.., apart from its demos)
    first_trial: int = 1


COMANIP_MODES = ("comanip-ml", "comanip-rb", "comanip-passive", "comanip-unyielding")
COMANIP_SOURCE = "the co-manipulation study's test phase (20 participants)"
VOTE = 10  # the voting buffer of the classifying modes: 10 predictions (80 ms at 125 Hz)
ASSEMBLY = ("assembly-hindsight", "assembly-fixed-sequence")
ASSEMBLY_SOURCE = "the assembly study's Table 2 (15 participants)"

COTRANSPORT = ("act", "act-force", "afc")
COTRANSPORT_SOURCE = "the force-aware action-chunking study's closed-loop evaluation"

PICK = ("dnf-anticipatory", "dnf-non-anticipatory")
PICK_SOURCE = "the pick-and-place study (10 participants, 20 trials per condition)"

PRESETS: dict[str, Preset] = {
    p.name: p
    for p in (
        Preset(
            "pick-and-place",
            "a person and a Panda pick three objects into a shared container; the robot's target from "
            "four coupled neural fields, with and without anticipation, 10 participants x 20 trials, "
            "closed loop (issue #6)",
            "pick-and-place",
            participants=10,
            trials=20,
            pipelines=PICK,
            closed_loop=True,
            condition="counterbalanced",
            order="",
            mixed_model={
                "title": "Idle time: linear mixed model (agent x condition)",
                "metrics": {"human": "pp_idle_time_human", "robot": "pp_idle_time_robot"},
                "factor": "agent",
            },
            findings=(
                {
                    "claim": "collisions are fewer with anticipation",
                    "metric": "pp_collisions",
                    "pipeline": "dnf-anticipatory",
                    "below": "dnf-non-anticipatory",
                    "source": PICK_SOURCE,
                },
                {
                    "claim": "collisions differ significantly between the conditions",
                    "metric": "pp_collisions",
                    "significant": True,
                    "source": PICK_SOURCE,
                },
                *(
                    {
                        "claim": f"the {agent}'s idle time does not differ significantly",
                        "metric": f"pp_idle_time_{agent}",
                        "significant": False,
                        "source": PICK_SOURCE,
                    }
                    for agent in ("human", "robot")
                ),
                {
                    "claim": "task duration does not differ significantly",
                    "metric": "task_completion_time",
                    "significant": False,
                    "source": PICK_SOURCE,
                },
            ),
            notes=(
                "Each trial is re-simulated under both conditions (paired); the order of the two "
                "conditions is counterbalanced by participant id parity (odd ids anticipatory first, "
                "recorded as each log's condition_order); synthetic participants neither learn nor tire, "
                "so the order cannot change their results.",
                "Collisions and task duration: Shapiro-Wilk on the paired differences of the "
                "participants' means, then paired t or Wilcoxon (V, p, r). Idle time: the linear mixed "
                "model agent x condition with random slopes for condition and agent within participant "
                "(section below); the study found no significant difference in idle time.",
                "The DNF parameters are the paper's Table 1 (pipeline parameter preset=paper); "
                "preset=reference-code gives the published implementation's values.",
            ),
        ),
        Preset(
            "cotransport",
            "force-aware action chunking on co-transport: ACT, ACT_force and AFC trained on 4 synthetic "
            "participants x 25 demonstrations (8:2 split), open loop on the held-out ones, then closed "
            "loop with the human model over 4 x 18 trials each (issue #8)",
            "cotransport",
            participants=4,
            trials=18,
            pipelines=COTRANSPORT,
            closed_loop=True,
            condition="plan",  # each trial's plan; the scenario numbers them 101..118 (never a demo's)
            train="cotransport",
            train_participants=4,
            train_trials=25,
            first_trial=101,
            analysis="auto",
            references=tuple(
                {"metric": "ct_collab_ratio", "pipeline": p, "published": v, "source": COTRANSPORT_SOURCE}
                for p, v in zip(COTRANSPORT, (62.76, 64.32, 75.43), strict=True)
            ),
            findings=(
                {
                    "claim": "AFC has the highest collaborative time ratio",
                    "metric": "ct_collab_ratio",
                    "pipeline": "afc",
                    "rank": "highest",
                    "source": COTRANSPORT_SOURCE,
                },
                {
                    "claim": "ACT_force's collaborative time ratio is above ACT's",
                    "metric": "ct_collab_ratio",
                    "pipeline": "act-force",
                    "above": "act",
                    "source": COTRANSPORT_SOURCE,
                },
                {
                    "claim": "ACT has the lowest collaborative time ratio",
                    "metric": "ct_collab_ratio",
                    "pipeline": "act",
                    "rank": "lowest",
                    "source": COTRANSPORT_SOURCE,
                },
            ),
            notes=(
                "Training: the three models are trained with the same seed and the same number of steps "
                "on the train split of the demonstrations (every trial with trial % 5 == 0 held out); the "
                "open-loop section below compares their instantaneous position error on the held-out "
                "demonstrations with the study's (AFC 0.0103 m, ACT_force 0.0181 m, ACT 0.0187 m).",
                "Closed loop: each participant's 18 trial plans are re-simulated with each model driving "
                "the robot's reference (predict 50 frames, execute 10, re-plan) while the human model "
                "guides the object by force; the collaborative time ratio is the share of pushing ticks "
                "(|F_xy| > 1 N) at which the object moves faster than 0.01 m/s within 90 degrees of the "
                "force.",
                "What is reproduced is an ordering, not the study's numbers: the participants are four "
                "synthetic force styles, the models a CPU configuration (width 64) trained for minutes, "
                "not the study's width-512 models; the findings below and the checks in the open-loop "
                "section say which orderings hold here.",
                "Chunk inference latency is wall-clock time and lies in `replay bench`'s co-transport "
                "section, never in these result files.",
            ),
        ),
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
            "assembly",
            "assembly with precedence constraints: the precedence algorithm with hindsight optimisation "
            "against a fixed sequence, 15 participants, closed loop with a Kinova JACO2 (issue #7)",
            "assembly",
            participants=15,
            trials=1,
            pipelines=ASSEMBLY,
            closed_loop=True,
            condition="plan",  # the logs hold each trial's plan; both algorithms are re-simulated
            order="random",
            analysis="anova-oneway",
            references=tuple(
                {"metric": m, "pipeline": p, "published": v, "source": ASSEMBLY_SOURCE}
                for m, values in (("robot_idle_pct", (42.3, 81.8)), ("human_idle_pct", (17.1, 5.2)))
                for p, v in zip(ASSEMBLY, values, strict=True)
            ),
            findings=(
                {
                    "claim": "the precedence algorithm leaves the robot idle less than the fixed sequence",
                    "metric": "robot_idle_pct",
                    "pipeline": "assembly-hindsight",
                    "below": "assembly-fixed-sequence",
                    "source": ASSEMBLY_SOURCE,
                },
                {
                    "claim": "the precedence algorithm leaves the human idle more than the fixed sequence",
                    "metric": "human_idle_pct",
                    "pipeline": "assembly-hindsight",
                    "above": "assembly-fixed-sequence",
                    "source": ASSEMBLY_SOURCE,
                },
            ),
            notes=(
                "The study's analysis is a one-way ANOVA between the two algorithms (F, df, p); the paired "
                "test (paired t or Wilcoxon by the normality of the differences) is shown beside it, since "
                "every participant met both.",
                "Table 2's figures are placed in the issue's order: the precedence algorithm first "
                "(robot idle 42.3 %, human idle 17.1 %), the fixed sequence second (81.8 %, 5.2 %).",
                "Algorithms are met in a random order per participant, as in the study; synthetic "
                "participants neither learn nor tire, so the order cannot change their results.",
                "Constraint violations must be zero for both algorithms.",
                "A Likert survey (eight items, four reverse-coded) can be added with --questionnaire "
                "answers.csv --scales fixtures/assembly_survey.toml.",
            ),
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
            condition="plan",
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


def write_trials(
    scenario: str,
    participants: int,
    trials: int,
    folder: Path,
    condition: str = "",
    seed: int = 0,
    first: int = 1,
) -> list[Path]:
    """Synthesise every (participant, trial) of ``scenario`` into ``folder`` as ``<log_id>.mcap``;
    trials are numbered from ``first``."""
    paths = []
    logs = synthesize_logs(scenario, participants, trials, seed=seed, condition=condition, first_trial=first)
    for log in logs:
        paths.append(folder / f"{log.metadata['log_id']}.mcap")
        write_log(log, paths[-1], "mcap")
    return paths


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
    logs = write_trials(preset.scenario, n_p, n_t, out / "logs", preset.condition, first=preset.first_trial)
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
        **({"mixed_model": dict(preset.mixed_model)} if preset.mixed_model else {}),
        **design_extra,
    }
    if preset.order == "latin-square":
        rows = latin_square(len(preset.pipelines))
        design["condition_order"] = {
            str(p): [preset.pipelines[i] for i in rows[(p - 1) % len(rows)]] for p in range(1, n_p + 1)
        }
    elif preset.order == "random":
        import numpy as np

        design["condition_order"] = {
            str(p): [
                preset.pipelines[i]
                for i in np.random.default_rng([p, 0x0DE]).permutation(len(preset.pipelines))
            ]
            for p in range(1, n_p + 1)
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
