"""Training data of the action-chunking policies: 50 Hz frames, filtering, normalisation, batches.

A co-transport log holds ``robot/wrench`` at 1 kHz (the robot's wrist F/T sensor between the
gripper and the tray: the person's push carried through the tray, with the tray's inertia, an
offset and noise; world frame, N and N·m) and ``robot/state`` at 100 Hz (x y z in m and the
first two columns of R(world←ee), the continuous 6-D rotation representation). The policy sees
frames at ``CONTROL_HZ`` (50 Hz, 20 ms): each frame is a zero-order hold (the latest sample at
or before the frame's time) of the state and of the force, and, when the model uses images, of
``camera/top``. The policy's state is the 9-D state plus the grasp point's velocity (vx vy vz,
m/s, world frame: the backward difference of the held positions over one frame, 0 at the first
frame), what the study's ACT sees when it has no images (``STATE_DIM`` 12); the pipelines
compute it the same way tick by tick (``with_velocity``).

Filtering. The force is low-passed by a 2nd-order Butterworth at ``FILTER_HZ`` (10 Hz):
- when building a training set, ZERO-PHASE (``sosfiltfilt``, forward and backward, on the
  whole 1 kHz signal): the filtered force then has no lag, so the force history a frame
  holds lines up in time with the motion it causes and the learnt mapping is not blurred by
  a delay; this needs the future of the signal, which only a whole recorded log has;
- when running online (the pipelines, ``zero_phase=False`` here), CAUSAL (``sosfilt`` with a
  per-channel state, at the tick rate, on the held samples): a live robot has no future to
  filter with. The causal filter lags (about 20 ms at low frequencies for 10 Hz); the
  policy absorbs that since it predicts the future anyway. ``CausalFilter`` is that filter,
  shared with the pipelines so that replaying a log offline gives exactly the online inputs.

Actions are relative: the positions of the next ``chunk`` frames minus the current one (m,
world axes). An absolute position 1 s ahead spans the whole work area, so its normalised error
dwarfs the few millimetres a grasp point moves in a frame; relative to now, the near frames are
small numbers a model gets right, and a chunk is the same motion wherever it starts.
The pipelines add the current position back (``Policy.predict_chunk``).

Normalisation: min-max per channel (state, force, action) over the training frames, to
[0, 1]; the actions per channel and per chunk step j, over every frame's relative chunk: a
step 20 ms ahead spans millimetres, a step 1 s ahead decimetres, and one range for all would
leave the near steps (the ones executed) a sliver of [0, 1]. The statistics travel in the
model file. A channel that never changes (a constant
rotation entry) gets a span of 1, so it maps to 0 instead of dividing by zero.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ...log import WRENCH_COLUMNS, Log

if TYPE_CHECKING:
    import torch

    from .config import PolicyConfig

CONTROL_HZ = 50.0  # policy frames, engine ticks
FILTER_HZ = 10.0  # force low-pass cut-off
FILTER_ORDER = 2
FORCE, STATE, CAMERA = "robot/wrench", "robot/state", "camera/top"
STATE_COLUMNS = ("x", "y", "z", "r11", "r21", "r31", "r12", "r22", "r32")
POLICY_STATE_COLUMNS = STATE_COLUMNS + ("vx", "vy", "vz")
STATE_DIM = len(POLICY_STATE_COLUMNS)
FRAME_NS = int(round(1e9 / CONTROL_HZ))
_MIN_SPAN = 1e-9


def feature_layout(cfg: PolicyConfig) -> dict[str, Any]:
    """What a model's inputs and outputs mean: streams, columns, rates, windows (plain data).

    A model file stores it; a file whose layout differs from the program's is refused."""
    images = bool(cfg.image_encoder)
    return {
        "streams": {"force": FORCE, "state": STATE, "images": CAMERA if images else ""},
        "force_columns": list(WRENCH_COLUMNS),
        "state_columns": list(POLICY_STATE_COLUMNS),
        "action_columns": ["dx", "dy", "dz"],
        "actions": "relative: the next chunk frames' positions minus the current position (m, world axes)",
        "control_hz": CONTROL_HZ,
        "filter": {"kind": "butterworth", "order": FILTER_ORDER, "cutoff_hz": FILTER_HZ},
        "force_window": int(cfg.force_window),
        "force_horizon": int(cfg.force_horizon),
        "chunk": int(cfg.chunk),
        "image_shape": [int(v) for v in cfg.image_shape] if images else [0, 0],
    }


# -- filtering ------------------------------------------------------------------------------------
def butter_sos(rate_hz: float) -> np.ndarray:
    """The force low-pass (2nd-order Butterworth, 10 Hz) as second-order sections at ``rate_hz``."""
    from scipy.signal import butter

    if not rate_hz > 2 * FILTER_HZ:
        raise ValueError(
            f"a {FILTER_HZ:g} Hz low-pass needs a rate above {2 * FILTER_HZ:g} Hz, not {rate_hz:g}"
        )
    return butter(FILTER_ORDER, FILTER_HZ, btype="low", fs=rate_hz, output="sos")


def filter_zero_phase(x: np.ndarray, rate_hz: float) -> np.ndarray:
    """``x`` (N, C) filtered forward and backward (no lag; needs the whole signal)."""
    from scipy.signal import sosfiltfilt

    sos = butter_sos(rate_hz)
    if len(x) < 2:
        return np.array(x, dtype=np.float64)
    pad = min(3 * (2 * len(sos) + 1), len(x) - 1)  # scipy's default, shortened for short logs
    return sosfiltfilt(sos, x, axis=0, padlen=pad)


class CausalFilter:
    """The same low-pass run causally, one sample at a time, with a per-channel state.

    The state starts at the steady state of the first sample (no start-up transient from zero).
    """

    def __init__(self, rate_hz: float, channels: int = 6) -> None:
        from scipy.signal import sosfilt_zi

        self.sos = butter_sos(rate_hz)
        self._zi_unit = sosfilt_zi(self.sos)[:, :, None]  # (sections, 2, 1)
        self.channels = channels
        self.zi: np.ndarray | None = None

    def reset(self) -> None:
        self.zi = None

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """The filtered value of the next sample ``x`` (C,)."""
        from scipy.signal import sosfilt

        x = np.asarray(x, dtype=np.float64).reshape(1, -1)
        if self.zi is None:
            self.zi = self._zi_unit * x[0][None, None, :]
        y, self.zi = sosfilt(self.sos, x, axis=0, zi=self.zi)
        return y[0]

    def block(self, x: np.ndarray) -> np.ndarray:
        """The filtered values of consecutive samples ``x`` (N, C), continuing the state."""
        from scipy.signal import sosfilt

        x = np.asarray(x, dtype=np.float64)
        if not len(x):
            return x.copy()
        if self.zi is None:
            self.zi = self._zi_unit * x[0][None, None, :]
        y, self.zi = sosfilt(self.sos, x, axis=0, zi=self.zi)
        return y


# -- frames ---------------------------------------------------------------------------------------
def _hold(t_ns: np.ndarray, values: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Zero-order hold: the latest sample stamped at or before each time of ``at``."""
    idx = np.searchsorted(t_ns, at, side="right") - 1
    return values[np.clip(idx, 0, None)]


def source_name(log: Log, source: str | Path | None) -> str:
    return str(source) if source else str(log.metadata.get("log_id") or "the log")


def frames_from_log(
    log: Log, cfg: PolicyConfig, zero_phase: bool = True, source: str | Path | None = None
) -> dict[str, np.ndarray]:
    """The log as 50 Hz frames: ``t_ns`` (K,), ``state`` (K, 9), ``force`` (K, 6) filtered,
    ``position`` (K, 3) (x y z of the state, m, world frame) and ``images`` (K, H, W) when the
    model uses images.

    Frames run every 20 ms from the first time both the force and the state have a sample to
    the last time both still do. ``zero_phase`` (training) filters the 1 kHz force
    forward-backward before holding it; otherwise (online, the pipelines) the held force is
    filtered causally at 50 Hz, exactly as ``CausalFilter`` does tick by tick. Errors name
    ``source`` (the file) and the missing or malformed stream.
    """
    name = source_name(log, source)
    need = [FORCE, STATE] + ([CAMERA] if cfg.image_encoder else [])
    for stream in need:
        if stream not in log or not len(log[stream]):
            why = " (the model uses images)" if stream == CAMERA else ""
            raise ValueError(
                f"{name}: the log has no {stream!r} stream{why}; its streams: {', '.join(log.streams)}"
            )
    f, s = log[FORCE], log[STATE]
    if f.values.shape[1] != len(WRENCH_COLUMNS):
        raise ValueError(f"{name}: {FORCE!r} has {f.values.shape[1]} columns, not the 6 of a wrench")
    if s.values.shape[1] != len(STATE_COLUMNS):
        raise ValueError(
            f"{name}: {STATE!r} has {s.values.shape[1]} columns, not the 9 of {' '.join(STATE_COLUMNS)}"
        )
    start = max(int(f.t_ns[0]), int(s.t_ns[0]))
    end = min(int(f.t_ns[-1]), int(s.t_ns[-1]))
    if end < start:
        raise ValueError(f"{name}: {FORCE!r} and {STATE!r} do not overlap in time")
    t = np.arange(start, end + 1, FRAME_NS, dtype=np.int64)
    if zero_phase:
        rate = f.rate_hz()
        force = _hold(f.t_ns, filter_zero_phase(f.values, rate), t)
    else:
        force = CausalFilter(CONTROL_HZ).block(_hold(f.t_ns, f.values, t))
    held = _hold(s.t_ns, s.values, t)
    out = {"t_ns": t, "state": with_velocity(held), "force": force, "position": held[:, :3].copy()}
    if cfg.image_encoder:
        h, w = (int(v) for v in cfg.image_shape)
        cam = log[CAMERA]
        if cam.values.shape[1] != h * w:
            raise ValueError(f"{name}: {CAMERA!r} has {cam.values.shape[1]} columns, not {h}×{w}")
        out["images"] = _hold(cam.t_ns, cam.values, t).reshape(len(t), h, w)
    return out


def with_velocity(state: np.ndarray, previous: np.ndarray | None = None) -> np.ndarray:
    """The policy's state: ``state`` (K, 9) with the velocity of its positions appended (K, 12),
    the backward difference over one frame (m/s); the first row's velocity is from ``previous``
    (the position one frame before, (3,)), else 0."""
    st = np.atleast_2d(np.asarray(state, dtype=np.float64))
    pos = st[:, :3]
    before = np.vstack(
        [pos[:1] if previous is None else np.asarray(previous, dtype=np.float64)[None, :3], pos[:-1]]
    )
    return np.hstack([st, (pos - before) * CONTROL_HZ])


# -- normalisation --------------------------------------------------------------------------------
KINDS = ("state", "force", "action")


@dataclass(frozen=True)
class Normaliser:
    """Per-channel min-max statistics: ``lo[kind]`` and ``hi[kind]`` (C,) in the channel's unit."""

    lo: Mapping[str, np.ndarray]
    hi: Mapping[str, np.ndarray]

    @staticmethod
    def fit(frames: Sequence[Mapping[str, np.ndarray]], chunk: int = 50) -> Normaliser:
        """Statistics over every frame of ``frames``: state and force per channel (C,); the
        actions per step and channel (``chunk``, 3), over every relative position
        ``position[k + j] − position[k]``, j = 1..``chunk``, within a log."""
        if not frames:
            raise ValueError("no frames to fit the normaliser on")
        cat = {
            "state": np.concatenate([f["state"] for f in frames]),
            "force": np.concatenate([f["force"] for f in frames]),
        }
        lo = {k: v.min(axis=0) for k, v in cat.items()}
        hi = {k: v.max(axis=0) for k, v in cat.items()}
        steps = [relative_steps(f["position"], chunk) for f in frames]
        lo["action"] = np.nanmin(np.stack([a for a, _ in steps]), axis=0)
        hi["action"] = np.nanmax(np.stack([b for _, b in steps]), axis=0)
        # a step no log is long enough for: its neighbour's range
        for arr in (lo["action"], hi["action"]):
            for j in range(1, len(arr)):
                arr[j] = np.where(np.isfinite(arr[j]), arr[j], arr[j - 1])
        return Normaliser(lo, hi)

    def span(self, kind: str) -> np.ndarray:
        d = np.asarray(self.hi[kind]) - np.asarray(self.lo[kind])
        return np.where(d > _MIN_SPAN, d, 1.0)

    def apply(self, kind: str, x: np.ndarray) -> np.ndarray:
        """``x`` (..., C) in the channel's unit to [0, 1] over the training range."""
        return (np.asarray(x, dtype=np.float64) - self.lo[kind]) / self.span(kind)

    def invert(self, kind: str, x: np.ndarray) -> np.ndarray:
        """Normalised ``x`` (..., C) back to the channel's unit."""
        return np.asarray(x, dtype=np.float64) * self.span(kind) + self.lo[kind]

    def to_json(self) -> dict[str, Any]:
        return {
            k: {"min": np.asarray(self.lo[k]).tolist(), "max": np.asarray(self.hi[k]).tolist()} for k in KINDS
        }

    @staticmethod
    def from_json(d: Mapping[str, Any]) -> Normaliser:
        """The inverse of ``to_json`` (the actions' statistics are per step: (chunk, 3))."""
        try:
            lo = {k: np.asarray(d[k]["min"], dtype=np.float64) for k in KINDS}
            hi = {k: np.asarray(d[k]["max"], dtype=np.float64) for k in KINDS}
        except (KeyError, TypeError) as exc:
            raise ValueError(f"not normaliser statistics (missing {exc})") from None
        return Normaliser(lo, hi)


def relative_steps(position: np.ndarray, chunk: int) -> tuple[np.ndarray, np.ndarray]:
    """Per chunk step j = 1..``chunk``, the min and max (``chunk``, 3) of
    ``position[k + j] − position[k]`` over a log (NaN for a j longer than the log), padded frames
    included as the dataset pads them (the last frame repeated)."""
    p = np.asarray(position, dtype=np.float64)
    lo = np.full((int(chunk), p.shape[1]), np.nan)
    hi = lo.copy()
    for j in range(1, int(chunk) + 1):
        if len(p) < 2:
            break
        d = p[np.minimum(np.arange(len(p) - 1) + j, len(p) - 1)] - p[:-1]
        lo[j - 1], hi[j - 1] = d.min(axis=0), d.max(axis=0)
    return lo, hi


# -- the dataset ----------------------------------------------------------------------------------
class PolicyDataset:
    """Normalised frames of several logs and the batches the models train on.

    A sample is a frame k of one log (every frame that has at least one future frame):
    ``state`` (9,) at k, ``force`` (W, 6) at k−W+1..k (frames before the log's start repeat its
    first frame), ``actions`` (C, 3) positions at k+1..k+C minus the position at k, with
    ``is_pad`` True past the log's end (the padded rows repeat the last frame),
    ``future_force`` (H, 6) at k+1..k+H with ``future_pad``, and ``images`` (H_img, W_img) at k
    when configured.
    """

    def __init__(self, frames: Sequence[Mapping[str, np.ndarray]], cfg: PolicyConfig, normaliser: Normaliser):
        self.cfg, self.normaliser = cfg, normaliser
        n = normaliser
        self.state = np.concatenate([n.apply("state", f["state"]) for f in frames]).astype(np.float32)
        self.force = np.concatenate([n.apply("force", f["force"]) for f in frames]).astype(np.float32)
        self.position = np.concatenate([f["position"] for f in frames])  # m, for relative actions
        self.images = (
            np.concatenate([f["images"] for f in frames]).astype(np.float32) if cfg.image_encoder else None
        )
        lengths = [len(f["state"]) for f in frames]
        starts = np.cumsum([0] + lengths[:-1])
        self.first = np.concatenate([np.full(k, s) for s, k in zip(starts, lengths, strict=True)]).astype(
            np.int64
        )
        self.last = np.concatenate(
            [np.full(k, s + k - 1) for s, k in zip(starts, lengths, strict=True)]
        ).astype(np.int64)
        # a sample needs one future frame to learn from
        self.index = np.flatnonzero(np.arange(len(self.first)) < self.last)
        if not len(self.index):
            raise ValueError("the logs are too short: no frame has a future frame")
        self.n_logs = len(frames)

    def __len__(self) -> int:
        return int(len(self.index))

    def samples(
        self, rows: np.ndarray, noise_rng: np.random.Generator | None = None
    ) -> dict[str, torch.Tensor]:
        """The batch of samples ``rows`` (indices into 0..len-1); with ``noise_rng``, uniform
        noise of ±cfg.noise (of the normalised range) is added to the inputs (state, force)."""
        import torch

        cfg = self.cfg
        g = self.index[np.asarray(rows, dtype=np.int64)]
        first, last = self.first[g, None], self.last[g, None]
        hist = np.maximum(g[:, None] + np.arange(-int(cfg.force_window) + 1, 1), first)
        fut_a = g[:, None] + np.arange(1, int(cfg.chunk) + 1)
        fut_f = g[:, None] + np.arange(1, int(cfg.force_horizon) + 1)
        state, force = self.state[g], self.force[hist]
        if noise_rng is not None and cfg.noise > 0:
            state = state + noise_rng.uniform(-cfg.noise, cfg.noise, state.shape).astype(np.float32)
            force = force + noise_rng.uniform(-cfg.noise, cfg.noise, force.shape).astype(np.float32)
        out = {
            "state": torch.from_numpy(np.ascontiguousarray(state)),
            "force": torch.from_numpy(np.ascontiguousarray(force)),
            "actions": torch.from_numpy(
                self.normaliser.apply(
                    "action", self.position[np.minimum(fut_a, last)] - self.position[g, None]
                ).astype(np.float32)
            ),
            "is_pad": torch.from_numpy(fut_a > last),
            "future_force": torch.from_numpy(self.force[np.minimum(fut_f, last)]),
            "future_pad": torch.from_numpy(fut_f > last),
        }
        if self.images is not None:
            out["images"] = torch.from_numpy(self.images[g])
        return out

    def batch(self, rng: np.random.Generator, size: int, train: bool = True) -> dict[str, torch.Tensor]:
        """``size`` samples drawn uniformly with ``rng``; noise only when ``train``."""
        rows = rng.integers(0, len(self), size=int(size))
        return self.samples(rows, rng if train else None)


__all__ = [
    "CAMERA",
    "CONTROL_HZ",
    "FILTER_HZ",
    "FORCE",
    "STATE",
    "STATE_COLUMNS",
    "CausalFilter",
    "Normaliser",
    "PolicyDataset",
    "feature_layout",
    "filter_zero_phase",
    "frames_from_log",
]
