"""The co-transport preset's training step (issue #8): demonstrations, three policies, open loop.

``train_cotransport(out, participants, trials, progress)`` (a ``replay.study.TrainingStep``):

1. synthesises ``participants`` × ``trials`` demonstrations (condition ``demo``: a teleoperator
   with its own plan and reaction time drives the robot, ``teleop``) into ``out/logs``; each
   log's ``split`` metadata (every trial with ``trial % 5 == 0`` is ``test``) divides them 8:2
   per participant;
2. trains ACT, ACT_force and AFC on the train split with the same seed and the same number of
   steps (``PRESET_STEPS``, chosen so that the three trainings together stay within the
   issue's 30 minutes on two cores) into ``out/models/<model>.pt``;
3. replays every test demonstration open loop through each trained pipeline (``act``,
   ``act-force``, ``afc``) at 50 Hz and pools the instantaneous position errors
   (``replay.metrics.cotransport.position_errors``) over the test demonstrations: their mean,
   standard deviation and range, and the mean over demonstrations of the cumulative-error
   slope; beside them the study's instantaneous errors, AFC with temporal ensembling
   (``afc-ens``), and two baselines with no training: a "hold current position" row (the
   constant chunk on the policies' cadence) and the known-admittance predictor
   (``ct-admittance``: the earlier demonstrator's admittance applied to the filtered wrist
   force, on the same cadence), the predictors a policy has to beat;
4. writes ``out/openloop.md`` and ``out/openloop.json`` (the report's "Open loop on the held-out
   demonstrations" section) and returns the models' paths as pipeline parameters.

For tests and quick looks, two environment variables shrink the training (the report's
design records both): ``REPLAY_COTRANSPORT_STEPS`` (steps per model) and
``REPLAY_COTRANSPORT_CONFIG`` (a JSON object of ``PolicyConfig`` fields, e.g.
``{"width": 16, "ff": 32}``). Shrinking the preset (``--participants``/``--trials``) shrinks the
demonstrations through ``replay.study_run.shrunk_training``. Wall-clock times are printed, never stored.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from replay.atomic import write_text_atomic
from replay.log import Log

SEED = 0
#: training steps per model for the full preset. Budget (issue #8): the three trainings together
#: within 30 min on two cores. Measured per step (batch 32, CPU configuration): ACT 24, ACT_force
#: 37, AFC 54 ms on a quiet machine (``python -m replay.learn.act.models``), about 270 ms for the
#: three on a loaded one (1500 steps each took 400 s); 5000 steps: ~10 min quiet, ~23 min loaded
PRESET_STEPS = 5000
STEPS_ENV, CONFIG_ENV = "REPLAY_COTRANSPORT_STEPS", "REPLAY_COTRANSPORT_CONFIG"
CONDITION = "demo"
#: pipeline name -> (model type, the study's name for it, its published instantaneous error in m)
MODELS: dict[str, tuple[str, str, float]] = {
    "act": ("act", "ACT", 0.0187),
    "act-force": ("act_force", "ACT_force", 0.0181),
    "afc": ("afc", "AFC", 0.0103),
}
HOLD = "hold the position at each re-plan"
#: further open-loop rows: pipeline -> (label, the model it runs: a MODELS pipeline or "" for none)
EXTRA: dict[str, tuple[str, str]] = {
    "afc-ens": ("AFC, temporal ensembling", "afc"),
    "ct-admittance": ("known admittance (no training)", ""),
}
STUDY_SOURCE = "the force-aware action-chunking study's open-loop evaluation (held-out demonstrations)"


def steps_and_config() -> tuple[int, dict[str, Any]]:
    """The steps per model and the ``PolicyConfig`` overrides in force (environment, else the preset's)."""
    steps = int(os.environ.get(STEPS_ENV) or PRESET_STEPS)
    if steps < 1:
        raise ValueError(f"{STEPS_ENV} must be at least 1, not {steps}")
    raw = os.environ.get(CONFIG_ENV, "").strip()
    overrides = json.loads(raw) if raw else {}
    if not isinstance(overrides, dict):
        raise ValueError(f"{CONFIG_ENV} must be a JSON object of PolicyConfig fields, not {raw!r}")
    return steps, overrides


def _say(progress: bool, msg: str) -> None:
    if progress:
        print(msg, file=sys.stderr, flush=True)


def hold_errors(run) -> np.ndarray:
    """The instantaneous errors of the constant chunk on the policy's own cadence: at each re-plan
    (every ``execute`` ticks from the policy's first target) the chunk is the log's
    ``robot/ee_pose`` there, held for the executed frames; target(t_i) is compared with the pose
    at t_{i+1} like the policy's, on the same ticks of ``run``."""
    from replay.log import Stream
    from replay.metrics.cotransport import position_errors
    from replay.metrics.signals import held_at, positions
    from replay.run import Run

    ee = positions(run.world, "robot/ee_pose")
    target = run.outputs.streams.get("command/target")
    if ee is None or target is None:
        return np.zeros(0)
    execute = max(1, int(run.config.params.get("execute", 1) or 1))
    live = np.flatnonzero(np.isfinite(target.values[:, 0]))
    plan_tick = np.arange(len(target.t_ns))
    if len(live):
        since = np.maximum(plan_tick - live[0], 0)
        plan_tick = np.where(plan_tick >= live[0], plan_tick - since % execute, plan_tick)
    values = held_at(ee, target.t_ns[plan_tick])
    values[~np.isfinite(target.values[:, 0])] = np.nan  # only where the policy had a target too
    held = Stream("command/target", target.t_ns, values, ("x", "y", "z"), ("m",) * 3, "world")
    return position_errors(Run(run.config, Log.from_streams([held]), run.world))


def _summary(per_demo: list[np.ndarray]) -> dict[str, float]:
    from replay.metrics.cotransport import cumulative_slope

    pooled = np.concatenate(per_demo) if per_demo else np.zeros(0)
    if not len(pooled):
        nan = float("nan")
        return {"error_mean": nan, "error_sd": nan, "error_range": nan, "slope": nan, "steps": 0}
    slopes = [cumulative_slope(e) for e in per_demo]
    slopes = [s for s in slopes if np.isfinite(s)]
    return {
        "error_mean": float(pooled.mean()),
        "error_sd": float(pooled.std()),
        "error_range": float(pooled.max() - pooled.min()),
        "slope": float(np.mean(slopes)) if slopes else float("nan"),
        "steps": int(len(pooled)),
    }


def evaluate_open_loop(
    test_logs: list[Path | Log], models: dict[str, str], progress: bool = False
) -> dict[str, Any]:
    """Every test log (a path or a read ``Log``) replayed open loop through each pipeline of
    ``models`` (pipeline -> model file); the pooled errors per pipeline and for the constant
    chunk, and per demo."""
    from replay.engine import run_open_loop
    from replay.learn.act.data import CONTROL_HZ
    from replay.pipelines import make_pipeline
    from replay.readers import open_log

    extra = {
        name: ({"model": models[m]} if m else {}) for name, (_, m) in EXTRA.items() if not m or m in models
    }
    errors: dict[str, list[np.ndarray]] = {name: [] for name in [*models, *extra, HOLD]}
    demos = []
    for path in test_logs:
        log = path if isinstance(path, Log) else open_log(path)
        name = "" if isinstance(path, Log) else Path(path).stem
        row: dict[str, Any] = {"log_id": str(log.metadata.get("log_id", name))}
        for name, model in models.items():
            run = run_open_loop(log, make_pipeline(name, model=model), rate_hz=CONTROL_HZ, seed=SEED)
            e = _errors(run)
            errors[name].append(e)
            row[name] = float(e.mean()) if len(e) else float("nan")
            if name == next(iter(models)):
                h = hold_errors(run)
                errors[HOLD].append(h)
                row[HOLD] = float(h.mean()) if len(h) else float("nan")
        for name, params in extra.items():
            run = run_open_loop(log, make_pipeline(name, **params), rate_hz=CONTROL_HZ, seed=SEED)
            e = _errors(run)
            errors[name].append(e)
            row[name] = float(e.mean()) if len(e) else float("nan")
        demos.append(row)
        _say(
            progress,
            f"  open loop {row['log_id']}: "
            + ", ".join(f"{k} {v:.4f}" for k, v in row.items() if k != "log_id"),
        )
    return {"pooled": {name: _summary(e) for name, e in errors.items()}, "demos": demos}


def _errors(run) -> np.ndarray:
    from replay.metrics.cotransport import position_errors

    return position_errors(run)


def ordering_checks(pooled: dict[str, dict[str, float]]) -> list[dict[str, str]]:
    """The study's open-loop ordering (AFC < ACT_force < ACT in instantaneous error), checked on ours."""
    err = {name: pooled[name]["error_mean"] for name in MODELS if name in pooled}
    checks = []

    def check(claim: str, ok: bool | None) -> None:
        result = "not checked" if ok is None else ("reproduced" if ok else "not reproduced")
        checks.append({"claim": claim, "result": result})

    finite = {k: v for k, v in err.items() if np.isfinite(v)}
    have = len(finite) == len(MODELS)
    check("AFC has the lowest instantaneous error", min(finite, key=finite.get) == "afc" if have else None)
    check("ACT_force's error is below ACT's", finite["act-force"] < finite["act"] if have else None)
    return checks


def hold_sentence(pooled: dict[str, dict[str, float]]) -> str:
    """How the policies compare with holding the current position, in words."""
    hold = pooled.get(HOLD, {}).get("error_mean", float("nan"))
    if not np.isfinite(hold):
        return ""
    beat = [label for name, (_, label, _) in MODELS.items() if pooled[name]["error_mean"] < hold]
    adm = pooled.get("ct-admittance", {}).get("error_mean", float("nan"))
    beat_adm = [label for name, (_, label, _) in MODELS.items() if pooled[name]["error_mean"] < adm]
    tail = (
        f" The known-admittance predictor errs {adm:.4f} m: "
        + (f"{', '.join(beat_adm)} beat it." if beat_adm else "none of the three models beats it.")
        if np.isfinite(adm)
        else ""
    )
    return (
        "The constant predictor holds the position it sees at each re-plan for the executed frames, on "
        "the policies' own cadence (predict, execute 10, re-plan): it errs by how far the grasp point "
        "moves in up to 10 ticks, and a policy that knows where the person is heading beats it (the "
        "study reported no such row): "
        + (f"{', '.join(beat)} beat it." if beat else "none of the three models beats it here.")
        + tail
    )


def _fields(d: dict[str, Any]) -> str:
    return ", ".join(f"{k}={v}" for k, v in sorted(d.items()))


def markdown(result: dict[str, Any]) -> str:
    """The open-loop section as Markdown (its first line a ``# `` title the report drops)."""
    pooled, training = result["pooled"], result["training"]

    def mm(v: float) -> str:
        return f"{v:.4f}" if np.isfinite(v) else "n/a"

    lines = [
        "# Open loop on the held-out demonstrations",
        "",
        f"Every test demonstration ({result['test_demos']} of {result['demos']}, the `split` = test trials, "
        "every fifth per participant) replayed at 50 Hz through each trained policy; the instantaneous "
        "error at tick t_i is the distance from the policy's target to the demonstrated grasp point at "
        "t_{i+1}, pooled over the test demonstrations (mean, standard deviation, range); the slope of the "
        "cumulative error is per executed step, the mean over demonstrations.",
        "",
        "| model | pipeline | error mean (m) | error sd (m) | error range (m) | cumulative slope (m/step) "
        "| steps | study's error (m) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, (_, label, published) in MODELS.items():
        s = pooled[name]
        lines.append(
            f"| {label} | {name} | {mm(s['error_mean'])} | {mm(s['error_sd'])} | {mm(s['error_range'])} "
            f"| {mm(s['slope'])} | {s['steps']} | {published:.4f} |"
        )
    for name, (label, _) in EXTRA.items():
        if name in pooled:
            s = pooled[name]
            lines.append(
                f"| {label} | {name} | {mm(s['error_mean'])} | {mm(s['error_sd'])} | {mm(s['error_range'])} "
                f"| {mm(s['slope'])} | {s['steps']} | - |"
            )
    s = pooled[HOLD]
    lines.append(
        f"| {HOLD} (reference) | - | {mm(s['error_mean'])} | {mm(s['error_sd'])} | {mm(s['error_range'])} "
        f"| {mm(s['slope'])} | {s['steps']} | - |"
    )
    lines += ["", "Checked against the study's ordering:", ""]
    lines += [f"- {c['claim']}: **{c['result']}**" for c in result["checks"]]
    if hold_sentence(pooled):
        lines += ["", hold_sentence(pooled)]
    lines += [
        "",
        f"Training: {training['train_demos']} train demonstrations "
        f"({training['participants']} participants × "
        f"{training['trials']} trials, condition `{CONDITION}`), {training['steps']} steps per model, "
        f"seed {training['seed']}, batch {training['batch']}, model width {training['width']}"
        + (
            " (shrunk: " + ", ".join(f"{k}={v}" for k, v in training["overrides"].items()) + ")"
            if training["overrides"]
            else ""
        )
        + ".",
        "",
        "| model | first loss | last loss |",
        "|---|---|---|",
    ]
    for name, (_, label, _) in MODELS.items():
        info = training["models"][name]
        lines.append(f"| {label} | {info['first_loss']:.4f} | {info['last_loss']:.4f} |")
    lines += [
        "",
        f"Study's figures: {STUDY_SOURCE}. Our demonstrations come from synthetic participants with four "
        "force styles, our models are the CPU configuration trained for minutes rather than the study's "
        "width-512 models trained on a GPU: the comparison is of orderings, not of absolute errors.",
    ]
    return "\n".join(lines) + "\n"


def train_cotransport(
    out: Path, participants: int, trials: int, progress: bool = True
) -> tuple[dict[str, dict[str, Any]], dict[str, Any]]:
    """Demonstrations, the three policies trained with the same seed, their open-loop evaluation
    on the test split (see the module's docstring); returns pipeline parameters and the design's
    ``training`` and ``open_loop`` entries."""
    from replay.learn.act.config import PolicyConfig
    from replay.learn.act.train import train_policy
    from replay.readers import open_log
    from replay.study_run import write_trials

    steps, overrides = steps_and_config()
    paths = write_trials("cotransport", participants, trials, out / "logs", CONDITION)
    # read once: the three trainings and the open-loop evaluation share them
    logs = [open_log(p) for p in paths]
    train = [g for g in logs if str(g.metadata.get("split", "train")) == "train"]
    test = [g for g in logs if str(g.metadata.get("split", "train")) == "test"]
    if not train:
        raise ValueError(
            f"no train-split demonstrations among {len(paths)} (participants {participants}, trials {trials})"
        )
    models: dict[str, str] = {}
    info: dict[str, dict[str, Any]] = {}
    cfg = None
    for name, (model, label, _) in MODELS.items():
        cfg = PolicyConfig(model=model, **overrides)
        path = out / "models" / f"{model}.pt"
        _say(progress, f"training {label} ({steps} steps on {len(train)} demonstrations)")
        t0 = time.perf_counter()
        # a model trained before into this folder by the same training is kept: the preset run again
        # costs its closed loop, not its 15 minutes of training
        res = train_policy(train, cfg, path, steps, seed=SEED, progress=progress, split="train", reuse=True)
        took = time.perf_counter() - t0  # printed only: wall time is not reproducible
        how = "kept from an identical earlier training" if res.get("reused") else f"in {took:.0f} s"
        _say(progress, f"  {label}: loss {res['first_loss']:.4f} -> {res['last_loss']:.4f} {how}")
        models[name] = str(path.resolve())
        info[name] = {"first_loss": res["first_loss"], "last_loss": res["last_loss"], "frames": res["frames"]}
    training = {
        "participants": participants,
        "trials": trials,
        "demos": len(paths),
        "train_demos": len(train),
        "test_demos": len(test),
        "steps": steps,
        "seed": SEED,
        "batch": cfg.batch,
        "width": cfg.width,
        "overrides": overrides,
        "models": info,
    }
    evaluation = evaluate_open_loop(test, models, progress)
    result = {
        "demos": len(paths),
        "test_demos": len(test),
        "pooled": evaluation["pooled"],
        "per_demo": evaluation["demos"],
        "checks": ordering_checks(evaluation["pooled"]),
        "published": {name: pub for name, (_, _, pub) in MODELS.items()},
        "training": training,
    }
    out.mkdir(parents=True, exist_ok=True)
    text = json.dumps(result, indent=2, sort_keys=True, default=float) + "\n"
    write_text_atomic(out / "openloop.json", text)
    write_text_atomic(out / "openloop.md", markdown(result))
    params: dict[str, dict[str, Any]] = {name: {"model": path} for name, path in models.items()}
    params["afc-ens"] = {"model": models["afc"]}
    design = {
        "training": training,
        "open_loop": {
            name: {k: v for k, v in s.items() if k != "steps"} for name, s in evaluation["pooled"].items()
        },
        # shown in the report, from the file written above (relative to the comparison's folder)
        "sections": [{"title": "Open loop on the held-out demonstrations", "file": "train/openloop.md"}],
    }
    return params, design
