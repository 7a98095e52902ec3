"""Commands that build feature tables and train models: ``features``, ``train``, ``train-policy``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from .common import Commands, _names, _saved_labels, err

commands = Commands()


@commands.command()
def features(
    logs: Annotated[list[str], typer.Argument(help="Logs, directories of logs, or globs.")],
    out: Annotated[Path, typer.Option(help="The table to write: .parquet or .csv.")],
    per: Annotated[str, typer.Option(help="One row per tick, window or segment.")] = "window",
    window_s: Annotated[float, typer.Option(help="Window length for --per window (s).")] = 0.16,
    rate: Annotated[
        float | None,
        typer.Option(help="Control rate at which features are taken (Hz); default the log's scenario's."),
    ] = None,
    labels: Annotated[
        Path | None, typer.Option(help="A label store: take segments from it instead of the log's own.")
    ] = None,
    annotator: Annotated[str, typer.Option(help="Whose labels, with --labels.")] = "",
) -> None:
    """Build a labelled table of haptic features (per tick, window or label segment) from logs."""
    import pandas as pd

    from ..atomic import atomic_path
    from ..features import feature_table
    from ..prepare import prepare_log
    from ..report.compare import find_logs

    if out.suffix not in (".parquet", ".csv"):
        raise ValueError(f"{out}: the table must be .parquet or .csv")
    if labels is not None and not annotator:
        raise ValueError("--labels needs --annotator (whose labels to use)")
    paths = [p for spec in logs for p in find_logs(spec)]
    tables = []
    for path in paths:
        prepared = prepare_log(path, rate_hz=rate)
        log = prepared.log
        segments = None
        if labels is not None:
            from ..labeling import LabelStore

            log_id = str(log.metadata.get("log_id") or path.stem)
            (doc,) = _saved_labels(LabelStore(labels), log_id, (annotator,))
            segments = doc.segments
        tables.append(feature_table(log, prepared.rate_hz, per, window_s, segments))
    table = pd.concat(tables, ignore_index=True)
    with atomic_path(out) as tmp:
        table.to_parquet(tmp, index=False) if out.suffix == ".parquet" else table.to_csv(tmp, index=False)
    counts = ", ".join(f"{k or '(none)'} {v}" for k, v in sorted(table.label.value_counts().items()))
    err.print(f"wrote {out}: {len(table)} rows from {len(paths)} logs; labels: {counts}", markup=False)


@commands.command()
def train(
    source: Annotated[
        list[str], typer.Argument(help="Logs, directories or globs of logs, or one feature table (.parquet).")
    ],
    out: Annotated[Path, typer.Option(help="Directory for the training report and the model files.")],
    models: Annotated[
        str, typer.Option(help="Comma-separated: rf, svm, mlp, rules, rules-thesis.")
    ] = "rf,svm,mlp,rules",
    feature_set: Annotated[
        str, typer.Option("--features", help="all (30) or force (the 15 force features).")
    ] = "all",
    grid: Annotated[
        str, typer.Option(help="full (the study's grids, ten CVs) or quick (one each, 3 CVs).")
    ] = "full",
    labels: Annotated[
        Path | None, typer.Option(help="A label store: take segments from it instead of the logs' own.")
    ] = None,
    annotator: Annotated[str, typer.Option(help="Whose labels, with --labels.")] = "",
    per: Annotated[
        str, typer.Option(help="Rows of the feature table built from logs: window or tick.")
    ] = "window",
    window_s: Annotated[float, typer.Option(help="Window length for --per window (s).")] = 0.16,
    seed: Annotated[int, typer.Option(help="Seed of the K-fold shuffles, subsamples and models.")] = 0,
    jobs: Annotated[int, typer.Option(help="Parallel fits (the results do not depend on it).")] = 2,
) -> None:
    """Train the pattern classifiers (grid search, ten cross-validations) and write their report."""
    import time

    from ..learn.train import read_table, table_from_logs, train_models
    from ..report.compare import find_logs

    t0 = time.perf_counter()
    table = read_table(source[0]) if len(source) == 1 else None
    if table is None:
        if per not in ("window", "tick"):
            raise ValueError(f"--per must be window or tick, not {per!r}")
        paths = [p for spec in source for p in find_logs(spec)]
        table = table_from_logs(paths, per, window_s, labels=labels, annotator=annotator, n_jobs=jobs)
        err.print(f"feature table: {len(table)} rows from {len(paths)} logs", markup=False)
    result = train_models(
        table, _names(models), feature_set, grid, n_jobs=jobs, seed=seed, out=out, progress=err.print
    )
    s = result["summary"]
    for fam in s["models"]:
        f = s["families"][fam]
        pc = " ".join(f"{k} {100 * v:.1f}" for k, v in f["per_class"].items() if v is not None)
        print(f"{f['name']}: {100 * f['accuracy']:.1f} % ({pc}); best {f['best_label']}")
    print(f"wrote {out}/table43.md, {len(result['files'])} files, in {time.perf_counter() - t0:.0f} s")


@commands.command("train-policy")
def train_policy_cmd(
    model: Annotated[str, typer.Option(help="act, act_force (or act-force) or afc.")],
    logs: Annotated[str, typer.Option(help="A directory of logs, a glob, or one log (co-transport demos).")],
    out: Annotated[
        Path, typer.Option(help="The model file to write (checkpoints go to checkpoints/<stem>/ beside it).")
    ],
    steps: Annotated[int, typer.Option(help="Optimiser steps.")] = 2000,
    seed: Annotated[
        int, typer.Option(help="Seed of the weights, batches and noise; the same seed, the same file.")
    ] = 0,
    resume: Annotated[
        bool, typer.Option("--resume", help="Continue from the latest matching checkpoint.")
    ] = False,
    split: Annotated[
        str, typer.Option(help="Logs to train on: train (metadata split; none counts as train) or all.")
    ] = "train",
    checkpoint_every: Annotated[int, typer.Option(help="Steps between checkpoints (0: none).")] = 500,
    width: Annotated[int | None, typer.Option(help="Model width (default: the CPU configuration's).")] = None,
    heads: Annotated[int | None, typer.Option(help="Attention heads.")] = None,
    ff: Annotated[int | None, typer.Option(help="Feed-forward width.")] = None,
    enc_layers: Annotated[int | None, typer.Option(help="Transformer encoder layers.")] = None,
    dec_layers: Annotated[int | None, typer.Option(help="Transformer decoder layers.")] = None,
    chunk: Annotated[int | None, typer.Option(help="Frames per predicted chunk (50 Hz).")] = None,
    execute: Annotated[int | None, typer.Option(help="Frames executed per chunk before re-planning.")] = None,
    batch: Annotated[int | None, typer.Option(help="Batch size.")] = None,
    lr: Annotated[float | None, typer.Option(help="Learning rate (AdamW).")] = None,
    noise: Annotated[
        float | None, typer.Option(help="Input noise, fraction of the normalised range (< 0.03).")
    ] = None,
    progress: Annotated[
        bool, typer.Option("--progress/--no-progress", help="Show the progress bar with the loss.")
    ] = True,
) -> None:
    """Train an action-chunking policy (ACT, ACT_force, AFC) on co-transport logs and write its model file."""
    from ..learn.act import PolicyConfig
    from ..learn.act.train import train_policy

    if split not in ("train", "all"):
        raise ValueError(f"--split must be train or all, not {split!r}")
    given = {"width": width, "heads": heads, "ff": ff, "enc_layers": enc_layers, "dec_layers": dec_layers}
    given.update(chunk=chunk, execute=execute, batch=batch, lr=lr, noise=noise)
    cfg = PolicyConfig(model.strip(), **{k: v for k, v in given.items() if v is not None})
    r = train_policy(
        logs,
        cfg,
        out,
        steps,
        seed,
        resume=resume,
        progress=progress,
        checkpoint_every=checkpoint_every,
        split=None if split == "all" else split,
    )
    if resume and r["resumed_from"] is None:
        err.print("note: no matching checkpoint to resume from; trained from step 0", markup=False)
    again = f" (resumed at step {r['resumed_from']})" if r["resumed_from"] is not None else ""
    print(
        f"wrote {out}: {cfg.model}, {r['steps']} steps{again} on {r['logs']} logs ({r['frames']} frames), "
        f"loss {r['first_loss']:.4f} -> {r['last_loss']:.4f}, in {r['seconds']:.0f} s"
    )
