"""Training the action-chunking policies: deterministic on the CPU, with checkpoints and resume.

``train_policy`` builds the zero-phase training set from the logs of the train split, seeds
torch (weights, dropout, the CVAE's noise) and a numpy ``Generator`` (batches, input noise)
from ``seed``, runs with deterministic algorithms and a fixed thread count (so CPU reductions
always sum in the same order), and optimises AdamW over ``models.param_groups`` (the study's
learning rates, weight decay 1e-4) with gradient-norm clipping at ``cfg.clip``.

Every ``checkpoint_every`` steps it writes ``checkpoints/<model stem>/step-NNNNNNN.pt`` beside
the model file: weights, optimiser state, both generators' states, the step and the losses so
far, plus what the run depends on (config, seed, a digest of the training frames). Resuming
from the latest matching checkpoint continues the same sequence of batches and random draws,
so the final weights equal those of an uninterrupted run, bit for bit. The learning rate is
constant, so a checkpoint does not depend on the total step count either.
"""

from __future__ import annotations

import hashlib
import json
import re
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ...log import Log
from ..cache import source_digest
from .config import PolicyConfig
from .data import Normaliser, PolicyDataset, frames_from_log, source_name

CHECKPOINT_FORMAT = "hrc-replay-policy-checkpoint"
KEEP_CHECKPOINTS = 2  # the latest two: one may be half-written if the machine dies mid-save
THREADS = 1  # fixed, whatever the machine has: the sums, and so the weights, depend on it;
# one thread, since the small matrices gain little from two and a busy machine makes OpenMP
# threads spin: a tiny-config step took 40 ms on one thread and 1.1 s on two (two loaded cores)
_STEP_FILE = re.compile(r"step-(\d+)\.pt$")


def checkpoint_dir(out: str | Path) -> Path:
    """Where the checkpoints of the model file ``out`` go: ``<out's folder>/checkpoints/<stem>``."""
    out = Path(out)
    return out.parent / "checkpoints" / out.stem


def select_logs(
    logs: Sequence[Log | str | Path] | str | Path, split: str | None = "train"
) -> list[tuple[Log, str]]:
    """The logs (read if given as paths; a str/Path is a directory, glob or file) whose
    metadata ``split`` is ``split`` (a log without one counts as "train"); all with None."""
    if isinstance(logs, (str, Path)):
        from ...report.compare import find_logs

        logs = find_logs(logs)
    pairs = read_logs(list(logs))
    if split is None:
        return pairs
    return [(log, name) for log, name in pairs if str(log.metadata.get("split") or "train") == split]


def _digest(ds: PolicyDataset) -> str:
    h = hashlib.sha256()
    for a in (ds.state, ds.force, ds.position, ds.first, ds.last):
        h.update(np.ascontiguousarray(a).tobytes())
    if ds.images is not None:
        h.update(ds.images.tobytes())
    return h.hexdigest()


def _checkpoints(folder: Path) -> list[tuple[int, Path]]:
    if not folder.is_dir():
        return []
    found = [(int(m.group(1)), p) for p in folder.iterdir() if (m := _STEP_FILE.search(p.name))]
    return sorted(found)


def _save_checkpoint(folder: Path, step: int, state: dict[str, Any]) -> Path:
    import io

    import torch

    from ...atomic import write_atomic

    buf = io.BytesIO()
    torch.save(state, buf)
    path = folder / f"step-{step:07d}.pt"
    write_atomic(path, buf.getvalue())
    for _, old in _checkpoints(folder)[:-KEEP_CHECKPOINTS]:
        old.unlink(missing_ok=True)
    return path


def _load_checkpoint(path: Path, expect: dict[str, Any]) -> dict[str, Any]:
    import torch

    try:
        ck = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # damaged file: torch's own error types vary
        raise ValueError(f"{path}: not a readable checkpoint ({str(exc).splitlines()[0][:200]})") from None
    if not isinstance(ck, dict) or ck.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path}: not a policy checkpoint")
    for key, want in expect.items():
        if ck.get(key) != want:
            what = {"config": "configuration", "data": "training data", "seed": "seed"}.get(key, key)
            raise ValueError(
                f"{path}: the checkpoint was made with another {what}; train without --resume "
                "(or with the original settings)"
            )
    return ck


def _curve(losses: list[float], points: int = 100) -> list[float]:
    """The loss curve as at most ``points`` block means (for the model file's metadata)."""
    if not losses:
        return []
    size = max(1, -(-len(losses) // points))
    return [float(np.mean(losses[i : i + size])) for i in range(0, len(losses), size)]


def _bar(progress: bool, total: int, done: int):
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    cols = [
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("loss {task.fields[loss]}"),
        TimeElapsedColumn(),
        TextColumn("left"),
        TimeRemainingColumn(),
    ]
    bar = Progress(*cols, console=Console(stderr=True), disable=not progress)
    task = bar.add_task("training", total=total, completed=done, loss="-")
    return bar, task


def train_policy(
    logs: Sequence[Log | str | Path] | str | Path,
    cfg: PolicyConfig,
    out: str | Path,
    steps: int,
    seed: int = 0,
    resume: bool = False,
    progress: bool = True,
    checkpoint_every: int = 500,
    split: str | None = "train",
    threads: int = THREADS,
    reuse: bool = False,
) -> dict[str, Any]:
    """Train ``cfg.model`` for ``steps`` steps on the ``split`` logs (None: all) and write the
    model file ``out`` atomically (see ``model_file``).

    ``checkpoint_every`` steps (0: never) a checkpoint goes to ``checkpoint_dir(out)``; with
    ``resume`` training continues from the latest one made with the same config, seed and
    data (from scratch when there is none). Returns ``first_loss`` and ``last_loss`` (means of
    the first and last ten steps), ``losses``, ``steps``, ``seconds`` (wall clock),
    ``resumed_from`` (a step or None), ``logs``, ``frames``, ``model`` and ``checkpoints``.

    With ``reuse``, a model file ``out`` trained by the same code (package version and the sha256 of
    ``replay.learn.act``'s sources) with the same configuration, seed, steps, split and data (the
    frames' digest) is kept instead of training
    again (``reused`` is then True): the same training would give the same file, byte for byte.
    """
    import torch

    from .model_file import save_policy
    from .models import build_model, deterministic, make_optimizer

    t0 = time.perf_counter()
    steps, checkpoint_every = int(steps), int(checkpoint_every)
    if steps < 1:
        raise ValueError(f"steps must be at least 1, not {steps}")
    out = Path(out)
    pairs = select_logs(logs, split)
    if not pairs:
        raise ValueError(f"no training logs: none of the logs is in the {split!r} split")
    ds = _dataset(pairs, cfg)
    folder = checkpoint_dir(out)
    expect = {"config": cfg.to_json(), "seed": int(seed), "data": _digest(ds)}
    code = source_digest("replay.learn.act")  # the code that trains: changed code trains again
    if reuse:
        kept = _trained_before(out, expect, steps, split, len(ds), code)
        if kept is not None:
            return {**kept, "seconds": time.perf_counter() - t0, "logs": len(pairs), "model": str(out)}
    with deterministic(seed, threads):
        model = build_model(cfg)
        opt = make_optimizer(model, cfg)
        rng = np.random.default_rng(seed)
        losses: list[float] = []
        start, resumed = 0, None
        found = [(s, p) for s, p in _checkpoints(folder) if s <= steps]
        if resume and found:
            s, path = found[-1]
            ck = _load_checkpoint(path, expect)
            model.load_state_dict(ck["model"])
            opt.load_state_dict(ck["optimizer"])
            torch.set_rng_state(ck["torch_rng"])
            rng.bit_generator.state = json.loads(ck["numpy_rng"])
            losses = [float(v) for v in ck["losses"]]
            start = resumed = int(ck["step"])
        elif not resume:
            for _, old in _checkpoints(folder):  # a fresh run: stale checkpoints would mislead a resume
                old.unlink()
        model.train()
        bar, task = _bar(progress, steps, start)
        with bar:
            for step in range(start, steps):
                batch = ds.batch(rng, cfg.batch, train=True)
                loss = model(batch)["loss"]
                if not torch.isfinite(loss):
                    raise ValueError(
                        f"training diverged at step {step + 1} (loss {float(loss)}); lower the lr"
                    )
                opt.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.clip)
                opt.step()
                losses.append(float(loss.detach()))
                bar.update(task, advance=1, loss=f"{losses[-1]:.4f}")
                done = step + 1
                if checkpoint_every > 0 and done % checkpoint_every == 0 and done < steps:
                    state = {
                        "format": CHECKPOINT_FORMAT,
                        "step": done,
                        **expect,
                        "model": model.state_dict(),
                        "optimizer": opt.state_dict(),
                        "torch_rng": torch.get_rng_state(),
                        "numpy_rng": json.dumps(rng.bit_generator.state),
                        "losses": list(losses),
                    }
                    _save_checkpoint(folder, done, state)
        head, tail = losses[: min(10, len(losses))], losses[-min(10, len(losses)) :]
        meta = {
            "seed": int(seed),
            "steps": steps,
            "split": split or "all",
            # log ids (else file names), never paths: the file must not depend on the folder
            "logs": [str(log.metadata.get("log_id") or Path(name).name) for log, name in pairs],
            "frames": len(ds),
            "data": expect["data"],  # the frames' digest: a later run with reuse knows its data
            "code": code,
            "first_loss": float(np.mean(head)),
            "last_loss": float(np.mean(tail)),
            "loss_curve": _curve(losses),
        }
        save_policy(out, model, cfg, ds.normaliser, meta)
    return {
        "first_loss": meta["first_loss"],
        "last_loss": meta["last_loss"],
        "losses": losses,
        "steps": steps,
        "seconds": time.perf_counter() - t0,
        "resumed_from": resumed,
        "logs": len(pairs),
        "frames": len(ds),
        "model": str(out),
        "checkpoints": str(folder),
    }


def _trained_before(
    out: Path, expect: dict[str, Any], steps: int, split: str | None, frames: int, code: str
) -> dict[str, Any] | None:
    """What ``train_policy`` returns, from a model file at ``out`` made by the same training, or None."""
    import torch

    if not out.is_file():
        return None
    try:
        d = torch.load(out, map_location="cpu", weights_only=True)
        meta = d["meta"]
        from ... import __version__

        same = (
            d.get("package_version") == str(__version__)  # the code that trained it
            and d["config"] == expect["config"]
            and meta.get("seed") == expect["seed"]
            and meta.get("data") == expect["data"]
            and meta.get("code") == code
            and meta.get("steps") == steps
            and meta.get("split") == (split or "all")
        )
    except Exception:  # not a model file of ours, or another version: train again
        return None
    if not same:
        return None
    return {
        "first_loss": float(meta["first_loss"]),
        "last_loss": float(meta["last_loss"]),
        "losses": [],
        "steps": steps,
        "resumed_from": None,
        "frames": frames,
        "checkpoints": str(checkpoint_dir(out)),
        "reused": True,
    }


def _dataset(pairs: list[tuple[Log, str]], cfg: PolicyConfig) -> PolicyDataset:
    frames = [frames_from_log(log, cfg, True, name) for log, name in pairs]
    return PolicyDataset(frames, cfg, Normaliser.fit(frames, cfg.chunk))


def chunk_errors(policy: Any, logs: Sequence[Log | str | Path], stride: int = 1) -> dict[str, float]:
    """Mean position error (m) of predicted chunks on ``logs`` (zero-phase frames, every
    ``stride``-th frame, non-padded steps) beside two constant predictors: ``mean`` (the
    current position plus the training set's mid-range relative chunk) and ``hold`` (the
    current position for the whole chunk). For tests and quick checks; the study's metrics run
    through the pipelines."""
    cfg, n = policy.cfg, policy.normaliser
    err, err_mean, err_hold, count = 0.0, 0.0, 0.0, 0
    mid = (np.asarray(n.lo["action"]) + np.asarray(n.hi["action"])) / 2
    for log, name in read_logs(list(logs)):
        fr = frames_from_log(log, cfg, True, name)
        k_all = len(fr["state"])
        for k in range(0, k_all - 1, stride):
            hist = fr["force"][np.maximum(np.arange(k - cfg.force_window + 1, k + 1), 0)]
            img = fr["images"][k] if "images" in fr else None
            pos, _ = policy.predict_chunk(fr["state"][k], hist, img)
            fut = np.arange(k + 1, min(k + 1 + cfg.chunk, k_all))
            truth = fr["position"][fut]
            err += float(np.linalg.norm(pos[: len(fut)] - truth, axis=1).sum())
            err_mean += float(np.linalg.norm(truth - fr["position"][k] - mid[: len(fut)], axis=1).sum())
            err_hold += float(np.linalg.norm(truth - fr["position"][k], axis=1).sum())
            count += len(fut)
    return {"model": err / count, "mean": err_mean / count, "hold": err_hold / count}


def read_logs(logs: Sequence[Log | str | Path]) -> list[tuple[Log, str]]:
    """Each entry as (Log, name for errors): paths are read with ``replay.readers.open_log``."""
    out = []
    for item in logs:
        if isinstance(item, Log):
            out.append((item, source_name(item, None)))
        else:
            from ...readers import open_log

            out.append((open_log(item), str(item)))
    return out


def build_dataset(
    logs: Sequence[Log | str | Path], cfg: PolicyConfig, normaliser: Normaliser | None = None
) -> PolicyDataset:
    """Zero-phase frames of ``logs`` and a dataset over them, normalised by ``normaliser`` (by
    default fitted on these logs: pass the training set's for held-out logs)."""
    if not logs:
        raise ValueError("no logs to build a dataset from")
    frames = [frames_from_log(log, cfg, True, name) for log, name in read_logs(logs)]
    return PolicyDataset(frames, cfg, normaliser or Normaliser.fit(frames, cfg.chunk))


__all__ = ["THREADS", "checkpoint_dir", "chunk_errors", "select_logs", "train_policy"]
