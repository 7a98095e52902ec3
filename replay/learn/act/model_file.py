"""Policy model files: the weights with everything needed to use them safely.

A file (``torch.save`` of one dict, written atomically) holds plain data only, so it loads with
``torch.load(weights_only=True)`` (no pickled code runs): ``format``, ``format_version``,
``model_type`` ("act" | "act_force" | "afc"), ``config`` (``PolicyConfig.to_json``),
``normaliser`` (min-max statistics per channel), ``layout`` (``data.feature_layout``: the
streams, columns, rates, filter, force window and chunk the model was trained on),
``package_version``, ``meta`` (JSON data: seed, steps, training logs, losses) and
``state_dict`` (tensors). The bytes are those of an in-memory save, so the same weights and
metadata give the same file, whatever its name.

``load_policy`` refuses, with a ``ValueError`` naming the file, anything that is not such a
file, a model of another type than expected, and a feature layout other than this program's.
"""

from __future__ import annotations

import contextlib
import io
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ...atomic import write_atomic
from ..model_io import plain_meta
from .config import PolicyConfig
from .data import Normaliser, feature_layout

if TYPE_CHECKING:
    import torch

FORMAT = "hrc-replay-policy"
FORMAT_VERSION = 1


def policy_bytes(
    model: torch.nn.Module,
    cfg: PolicyConfig,
    normaliser: Normaliser,
    meta: Mapping[str, Any] | None = None,
    layout: Mapping[str, Any] | None = None,
) -> bytes:
    """The bytes ``save_policy`` writes (``layout`` overrides the computed one, for tests)."""
    import torch

    from ... import __version__

    payload = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "model_type": cfg.model,
        "config": cfg.to_json(),
        "normaliser": normaliser.to_json(),
        "layout": dict(layout) if layout is not None else feature_layout(cfg),
        "package_version": str(__version__),
        "meta": plain_meta(meta, "policy"),
        "state_dict": {k: v.detach().cpu().clone().contiguous() for k, v in model.state_dict().items()},
    }
    buf = io.BytesIO()  # in memory: torch names the archive after a file, not after a buffer
    torch.save(payload, buf)
    return buf.getvalue()


def save_policy(
    path: str | Path,
    model: torch.nn.Module,
    cfg: PolicyConfig,
    normaliser: Normaliser,
    meta: Mapping[str, Any] | None = None,
) -> Path:
    """Write the model file ``path`` atomically (the old file or the whole new one, never half)."""
    path = Path(path)
    write_atomic(path, policy_bytes(model, cfg, normaliser, meta))
    return path


@contextlib.contextmanager
def one_thread() -> Iterator[None]:
    """torch on one thread for the duration: the sums, and so the outputs, then do not depend on
    the machine, and a busy machine does not make OpenMP threads spin (a small chunk takes
    ~7 ms on one thread and ~270 ms on two on a loaded two-core machine)."""
    import torch

    prev = torch.get_num_threads()
    if prev != 1:
        torch.set_num_threads(1)
    try:
        yield
    finally:
        if prev != 1:
            torch.set_num_threads(prev)


@dataclass
class Policy:
    """A loaded policy: its config, normaliser, layout, metadata and the model in eval mode."""

    cfg: PolicyConfig
    normaliser: Normaliser
    model: Any
    layout: dict[str, Any] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)
    path: Path | None = None

    def predict_chunk(
        self, state: np.ndarray, force_hist: np.ndarray, image: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """One chunk from raw inputs: ``state`` (12,) (the 9-D state and the velocity, m, 1 and
        m/s, world frame; ``data.with_velocity``), ``force_hist``
        (force_window, 6) of filtered force (N, N·m; last row = now), ``image`` (H, W) in [0, 1]
        when the model uses images. Returns positions of the next ``chunk`` frames (chunk, 3)
        in m, world frame (the model's relative chunk added to the current position), and for
        AFC the predicted force (force_horizon, 6) in N and N·m (else None). Runs on one torch
        thread under ``torch.inference_mode``."""
        import torch

        n = self.normaliser
        s = torch.from_numpy(n.apply("state", state).astype(np.float32).reshape(1, -1))
        f = torch.from_numpy(n.apply("force", force_hist).astype(np.float32)[None])
        img = None
        if self.cfg.image_encoder:
            if image is None:
                raise ValueError(f"{self.path}: the model needs an image")
            img = torch.from_numpy(np.asarray(image, dtype=np.float32)[None])
        with one_thread(), torch.inference_mode():
            actions, future = self.model.predict(s, f, img)
        pos = np.asarray(state, dtype=np.float64)[:3] + n.invert("action", actions[0].numpy())
        return pos, (n.invert("force", future[0].numpy()) if future is not None else None)


def _diff(a: Mapping[str, Any], b: Mapping[str, Any]) -> str:
    """The first differing key of two layouts, worded for an error."""
    for k in sorted(set(a) | set(b)):
        if a.get(k) != b.get(k):
            return f"{k} is {a.get(k)!r} in the file but {b.get(k)!r} here"
    return ""


def load_policy(
    path: str | Path, expect_model: str | None = None, expect_layout: Mapping[str, Any] | None = None
) -> Policy:
    """Read a model file written by ``save_policy`` with ``torch.load(weights_only=True)``.

    ``expect_model`` ("act", "act_force"/"act-force", "afc") refuses another model type;
    ``expect_layout`` (keys of ``feature_layout``) refuses a file whose layout differs on them.
    A file whose layout differs from what this program computes for its configuration (other
    streams, columns, rates, filter) is always refused. Errors name the file and the mismatch.
    """
    import torch

    from .models import build_model

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such policy model file")
    try:
        d = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises RuntimeError, UnpicklingError, EOFError... for bad bytes
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ValueError(f"{path}: not a policy model file ({first[:200]})") from None
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        raise ValueError(f"{path}: not an hrc-replay policy model file")
    if d.get("format_version") != FORMAT_VERSION:
        raise ValueError(
            f"{path}: policy file format version {d.get('format_version')!r}; "
            f"this program reads version {FORMAT_VERSION}"
        )
    try:
        cfg = PolicyConfig.from_json(d["config"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{path}: the model's configuration is not valid ({exc})") from None
    kind = d.get("model_type")
    if kind != cfg.model:
        raise ValueError(f"{path}: model_type {kind!r} disagrees with its configuration's {cfg.model!r}")
    if expect_model is not None:
        want = PolicyConfig(expect_model).model if expect_model else expect_model
        if kind != want:
            raise ValueError(f"{path}: the file holds model type {kind!r}, but {want!r} is expected")
    layout = dict(d.get("layout") or {})
    here = feature_layout(cfg)
    if layout != here:
        raise ValueError(f"{path}: feature layout mismatch: {_diff(layout, here)}; retrain the model")
    if expect_layout is not None:
        sub = {k: layout.get(k) for k in expect_layout}
        if sub != dict(expect_layout):
            raise ValueError(f"{path}: feature layout mismatch: {_diff(sub, dict(expect_layout))}")
    try:
        normaliser = Normaliser.from_json(d["normaliser"])
    except (KeyError, ValueError) as exc:
        raise ValueError(f"{path}: no valid normaliser ({exc})") from None
    model = build_model(cfg)
    try:
        model.load_state_dict(d["state_dict"], strict=True)
    except (KeyError, RuntimeError) as exc:
        first = str(exc).strip().splitlines()[0]
        raise ValueError(
            f"{path}: the weights do not fit a {cfg.model!r} model of this configuration ({first})"
        ) from None
    model.eval()
    return Policy(cfg, normaliser, model, layout, dict(d.get("meta") or {}), path)


__all__ = ["FORMAT", "Policy", "load_policy", "one_thread", "policy_bytes", "save_policy"]
