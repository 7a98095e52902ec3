"""Dynamic Neural Fields: Amari fields, kernels, the two parameter presets and the four-field
architecture of the pick-and-place study (issue #6), with a leading batch-of-trials axis.

Each field obeys Amari's equation, integrated by forward Euler (Euler–Maruyama for the noise):

    τ u̇ = −u + h + s(x, t) + Σ_c [ (k_c * g(u_src))(x) + A_glob,c · Σ_x' g(u_src(x')) ] + q ξ(x, t)
    u ← u + Δt/τ · (−u + h + s + couplings + (q/√Δt) ξ),   g(u) = 1 / (1 + exp(−β (u − θ)))

Space is 50 cm sampled at Δx = 0.5 cm (100 samples); every kernel and stimulus width is in
*samples*, as in the study's published code (Table 1 of the paper gives no unit for the widths;
we read them the same way). Kernels are truncated at 5σ, not normalised, and convolved with zero
padding (no wrap-around: a peak at one edge does not excite the other edge). A Gaussian kernel
``A exp(−c d²/σ²)`` may carry global inhibition, a Mexican hat is
``A_exc exp(−c d²/σ_exc²) − A_inh exp(−c d²/σ_inh²)``; either adds ``A_glob · Σ output`` (A_glob < 0
inhibits). The factor c (``Coupling.exponent``) is 1 in the ``paper`` preset, as the paper's Eq. 2/3
write the kernels (exp(−d²/σ²)), and ½ in ``reference-code`` (exp(−d²/2σ²), the published code's
Gaussian). The integral ∫ k(x − x′) g(u(x′)) dx′ becomes a sum over samples with dx′ = 1 sample in
both presets: the widths are in samples, so one sample is the unit of x (a dx of 0.5 cm would
instead halve every coupling, which neither the paper's values nor the code's imply). The
paper's "A_glob" values are inhibition strengths (positive); the ``paper`` preset stores them
negated so that both presets use the code's sign convention.

Time is log time: τ and Δt are in ms of log time. The default Euler step is 20 ms (Δt/τ = 0.2,
one step per tick of the pick-and-place scenario's 50 Hz clock): small enough that forward Euler
follows the continuous dynamics closely (the error is first order in Δt/τ), large enough to run
far faster than real time. The study's implementation stepped a free-running loop at Δt = 65 ms;
``Architecture(..., dt_ms=65)`` reproduces that.

Update order. The study's simulation steps its elements in the order they were added: each
field first, then the kernels reading it. A field therefore sees its stimuli of the current step
and every field-to-field input (its own lateral kernel and every coupling) as computed from the
fields' outputs of the *previous* step. That is a synchronous update, which is what ``step`` does:
all coupling inputs come from the outputs before the step, stimuli are those of the step (as we
read the code; we did not run it). Its noise elements also step after their fields, so a field
gets the previous step's draw, which makes no difference for white noise.

Noise: by default a trial reads its noise from a shared table of 2**20 standard normals, from an
offset drawn with its own seed (``noise_table``; far cheaper than a generator per trial, which
``noise_table=False`` gives: the noise then dominated the batch's cost). It repeats after 52 s
of log time, longer than a trial.

Batch and single trial give bitwise-equal results: each trial has its own noise stream, every
elementwise operation acts on each trial's row alone, and the convolutions (one matrix product per
source field, all its targets at once) are computed exactly on a fixed-point grid (``quantise``),
so that BLAS's batch-dependent summation order cannot change a bit.

Layout: states and stimuli are (B, 4, N), trial axis first, but stored field-major: ``u`` is the
transposed view of a (4, B, N) block, so that one field of the whole batch is contiguous (a
strided (B, N) slice of a C-ordered (B, 4, N) array made every per-field operation several times
slower). Stimuli are best built the same way (``field_major``); any (B, 4, N) array works. A batch
computes the output only where some trial is above rest (``_rest``); that is a per-element saving,
where a single trial's cost is the number of numpy calls.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field, replace

import numpy as np

FIELDS = ("aol", "orl", "asl", "ael")
N_SAMPLES = 100
DX_CM = 0.5
LENGTH_CM = 50.0
OBJECT_SLOTS_CM = (12.5, 25.0, 37.5)
TRUNCATE_SIGMAS = 5.0


@dataclass(frozen=True)
class Coupling:
    """An input to field ``target`` from the output of field ``source`` through a kernel."""

    source: str
    target: str
    kind: str  # "gauss" or "mexican-hat"
    a: float  # amplitude (A, or A_exc for a Mexican hat)
    sigma: float  # samples (σ, or σ_exc)
    a_inh: float = 0.0
    sigma_inh: float = 0.0
    a_glob: float = 0.0  # added as a_glob * sum(output); negative inhibits
    #: c in exp(−c d²/σ²): ½ for the code's Gaussian, 1 for the paper's Eq. 2/3
    exponent: float = 0.5

    def weights(self) -> np.ndarray:
        """The kernel on offsets −R..R samples, R = ceil(5 σ) of the widest part (the truncation
        is the code's, kept for both forms)."""
        widest = max(self.sigma, self.sigma_inh)
        r = int(np.ceil(TRUNCATE_SIGMAS * widest))
        d = np.arange(-r, r + 1, dtype=np.float64)
        w = self.a * np.exp(-self.exponent * (d / self.sigma) ** 2)
        if self.kind == "mexican-hat":
            w = w - self.a_inh * np.exp(-self.exponent * (d / self.sigma_inh) ** 2)
        elif self.kind != "gauss":
            raise ValueError(f"unknown kernel kind {self.kind!r}")
        return w


@dataclass(frozen=True)
class DnfParams:
    """A parameter preset: field dynamics, stimuli and couplings."""

    name: str
    tau_ms: float = 100.0
    h: float = -5.0
    beta: float = 4.0
    theta: float = 0.0
    q: float = 0.05
    object_sigma: float = 3.0  # samples
    object_amplitude: float = 5.0
    hand_sigma: float = 4.0  # samples
    #: the AOL input's amplitude as a function of the hand's distance d (m) from the line of
    #: objects: "inverse" 1 / max(d, 0.01) (the code), "sigmoid" hand_gain · σ(−d / hand_length_m)
    #: (the paper's Eq. 5, σ(−d), with our scaling: see ``hand_amplitude``)
    hand_input: str = "inverse"
    hand_gain: float = 20.0
    hand_length_m: float = 0.15
    target_threshold: float = 0.1  # AEL samples above this vote for the robot's target
    couplings: tuple[Coupling, ...] = ()
    source: str = ""

    def without(self, source: str, target: str) -> DnfParams:
        """The same preset less one coupling (the non-anticipatory architecture drops ASL → AEL)."""
        kept = tuple(c for c in self.couplings if (c.source, c.target) != (source, target))
        return replace(self, couplings=kept, name=f"{self.name}-without-{source}-{target}")


G, MH = "gauss", "mexican-hat"


def _eq23(*args, **kw) -> Coupling:
    """A coupling with the paper's kernel form exp(−d²/σ²) (Eq. 2/3)."""
    return Coupling(*args, exponent=1.0, **kw)


PRESETS: dict[str, DnfParams] = {
    # The paper's Table 1. ORL has the Mexican hat (several objects held at once), the others a
    # Gaussian with global inhibition (one peak).
    "paper": DnfParams(
        "paper",
        q=0.05,
        hand_input="sigmoid",
        couplings=(
            _eq23("aol", "aol", G, 1.5, 1.0, a_glob=-0.05),
            _eq23("orl", "orl", MH, 2.0, 1.0, 1.5, 0.5),
            _eq23("asl", "asl", G, 1.5, 1.0, a_glob=-0.05),
            _eq23("ael", "ael", G, 2.8, 2.5, a_glob=-1.1),
            _eq23("aol", "asl", G, 0.755, 3.0),
            _eq23("orl", "asl", G, 0.7, 1.9),
            _eq23("orl", "ael", G, 1.5, 3.0),
            _eq23("asl", "ael", G, -2.5, 4.0),
        ),
        source="the study's Table 1",
    ),
    # The values the issue reads from the study's published implementation
    # (Jgocunha/vr-hr-joint-task with Jgocunha/dynamic-neural-field-composer). There the
    # Mexican hat ("lateral interactions", with global inhibition) is in ASL and AEL, ORL has a
    # plain Gaussian: the paper and the code disagree on which layers hold several peaks.
    "reference-code": DnfParams(
        "reference-code",
        q=0.001,
        couplings=(
            Coupling("aol", "aol", G, 1.5, 1.0),
            Coupling("asl", "asl", MH, 2.0, 1.0, 1.5, 0.5, a_glob=-0.1),
            Coupling("aol", "asl", G, 0.755, 2.4),
            Coupling("orl", "orl", G, 2.0, 1.0),
            Coupling("orl", "asl", G, 0.7, 1.9),
            Coupling("asl", "ael", G, -1.5, 1.0),
            Coupling("ael", "ael", MH, 8.143, 4.75, 5.677, 3.375, a_glob=-2.5),
            Coupling("orl", "ael", G, 1.5, 2.0),
        ),
        source="Jgocunha/vr-hr-joint-task (as the issue reads it)",
    ),
}


def sample_positions() -> np.ndarray:
    """Field coordinates of the samples (cm): 0, 0.5, ..., 49.5."""
    return np.arange(N_SAMPLES) * DX_CM


def gauss_stimulus(center_cm: np.ndarray, sigma: float, amplitude: np.ndarray) -> np.ndarray:
    """Gaussian stimuli (..., N): width ``sigma`` in samples, centres in cm, one per leading index."""
    x = np.arange(N_SAMPLES, dtype=np.float64)
    c = np.asarray(center_cm, dtype=np.float64)[..., None] / DX_CM
    return np.asarray(amplitude, dtype=np.float64)[..., None] * np.exp(-0.5 * ((x - c) / sigma) ** 2)


def sigmoid(u: np.ndarray, beta: float, theta: float, out: np.ndarray | None = None) -> np.ndarray:
    """1 / (1 + exp(−β (u − θ))), into ``out`` when given (the same operations either way)."""
    if theta:
        out = np.subtract(u, theta, out=out)
        np.multiply(out, -beta, out=out)
    else:  # u − 0 is u, bit for bit
        out = np.multiply(u, -beta, out=out)
    np.exp(out, out=out)
    np.add(out, 1.0, out=out)
    return np.reciprocal(out, out=out)


#: fixed-point grid of the coupling products: outputs and weights are rounded to multiples of
#: 2**-QUANT_BITS so that every product and partial sum of a convolution is exact in float64
QUANT_BITS = 20
_Q = float(2**QUANT_BITS)

#: from this many trials on, a step computes the output only of the samples some trial has above
#: rest (per source field) instead of one sigmoid over all four fields: fewer operations per trial,
#: more numpy calls per step. Both give the same bits (elementwise), so either may serve any batch.
SPARSE_OUTPUT_MIN_TRIALS = 8


def quantise(x: np.ndarray) -> np.ndarray:
    return np.round(np.asarray(x, dtype=np.float64) * _Q) / _Q


def coupling_matrix(c: Coupling) -> np.ndarray:
    """(N, N) matrix M with input = output @ M: the truncated kernel on |i − j| (zero beyond the
    edges, no wrap-around) plus ``a_glob`` everywhere, on the fixed-point grid."""
    w = c.weights()
    r = (len(w) - 1) // 2
    d = np.arange(N_SAMPLES)[:, None] - np.arange(N_SAMPLES)[None, :]
    m = np.where(np.abs(d) <= r, w[np.clip(d + r, 0, 2 * r)], 0.0) + c.a_glob
    return quantise(m)


def _quantised_output(u: np.ndarray, beta: float, theta: float, out: np.ndarray) -> np.ndarray:
    """2**QUANT_BITS · g(u) rounded to an integer, into ``out`` (which may be ``u``).

    The same bits as ``rint(sigmoid(u) · 2**20)``: dividing 2**20 by 1 + exp(·) rounds like
    taking the reciprocal and scaling it by a power of two."""
    if theta:
        np.subtract(u, theta, out=out)
        np.multiply(out, -beta, out=out)
    else:
        np.multiply(u, -beta, out=out)
    np.exp(out, out=out)
    np.add(out, 1.0, out=out)
    np.divide(_Q, out, out=out)
    return np.rint(out, out=out)


@dataclass
class _Source:
    """The couplings reading one field's output: one (N, N) block per target field."""

    index: int
    targets: tuple[int, ...]
    #: (n_targets, N, N): the coupling matrices divided by 2**20, so that the integer outputs of
    #: ``_quantised_output`` times these give the inputs exactly (a power-of-two scaling)
    matrices: np.ndarray


def _sources(params: DnfParams) -> list[_Source]:
    out = []
    for si, src in enumerate(FIELDS):
        cs = [c for c in params.couplings if c.source == src]
        targets: list[int] = []
        blocks: list[np.ndarray] = []
        for c in cs:
            ti = FIELDS.index(c.target)
            if ti in targets:  # two couplings between the same fields add up
                blocks[targets.index(ti)] = blocks[targets.index(ti)] + coupling_matrix(c)
            else:
                targets.append(ti)
                blocks.append(coupling_matrix(c))
        if blocks:
            out.append(_Source(si, tuple(targets), np.ascontiguousarray(np.stack(blocks) / _Q)))
    return out


#: the shared noise table: standard normals from a fixed seed. A trial reads 400 a step from its
#: own random offset, so it repeats after NOISE_TABLE_SIZE / 400 steps (52 s of log time at 20 ms).
NOISE_TABLE_SIZE = 2**20
_PER_STEP = len(FIELDS) * N_SAMPLES


@functools.cache
def noise_table() -> np.ndarray:
    t = np.random.default_rng(0x5EED_D9F).standard_normal(NOISE_TABLE_SIZE)
    t.setflags(write=False)
    return t


@functools.cache
def noise_rows(scale: float = 1.0) -> np.ndarray:
    """Every stretch of ``N_SAMPLES`` table entries (wrapping at the end) times ``scale``, as rows
    of a view: one field's noise of one step. The scaling is done once here, not every step."""
    t = noise_table() * scale
    return np.lib.stride_tricks.sliding_window_view(np.concatenate([t, t[:_PER_STEP]]), N_SAMPLES)


def field_major(trials: int) -> np.ndarray:
    """A zeroed (B, 4, N) array stored field-major (the transposed view of a (4, B, N) block), the
    layout ``Architecture.step`` works in: stimuli built in it cost no copy."""
    return np.zeros((len(FIELDS), trials, N_SAMPLES)).transpose(1, 0, 2)


@dataclass
class FieldState:
    """Activations ``u`` (B, 4, N) in ``FIELDS`` order, stored field-major (see the module
    docstring), and the step count. A value: ``step`` returns a new one, copy to branch."""

    u: np.ndarray
    steps: int = 0

    def copy(self) -> FieldState:
        return FieldState(np.copy(self.u, order="K"), self.steps)  # "K": keeps the layout


@dataclass
class Architecture:
    """The four coupled fields for ``trials`` trials at once.

    ``seeds`` (one per trial) seed each trial's own noise stream (its offset into the noise table,
    or its own generator with ``noise_table=False``), so a trial gives the same numbers alone or in
    any batch. ``anticipatory=False`` drops the ASL → AEL coupling. ``step`` uses preallocated
    scratch arrays: one ``Architecture`` steps one batch at a time (not thread-safe).
    """

    params: DnfParams
    seeds: tuple[int, ...] = (0,)
    anticipatory: bool = True
    dt_ms: float = 20.0
    noise_block: int = 64  # with noise_table=False: drawn per trial in blocks of this many steps
    noise_table: bool = True
    _sources: list = field(init=False, repr=False)

    def __post_init__(self) -> None:
        p = self.params if self.anticipatory else self.params.without("asl", "ael")
        self.active = p
        self._sources = _sources(p)
        # each target's contributions (source, block) in source order, for the sums of its inputs
        self._into: dict[int, list[tuple[int, int]]] = {}
        for k, s in enumerate(self._sources):
            for j, ti in enumerate(s.targets):
                self._into.setdefault(ti, []).append((k, j))
        # u at or below this gives an output of exactly 0 on the grid (2**20 / (1 + e**15.5) < 0.5)
        self._rest = p.theta - 15.5 / p.beta if p.beta > 0 else -np.inf
        self._noise_scale = p.q / np.sqrt(self.dt_ms)
        self._rngs = [np.random.default_rng([int(s), 0xD9F]) for s in self.seeds]
        self._noise = np.zeros((len(self.seeds), self.noise_block, len(FIELDS), N_SAMPLES))
        self._offsets = np.array([int(g.integers(NOISE_TABLE_SIZE)) for g in self._rngs], dtype=np.int64)
        self._field_offsets = (np.arange(len(FIELDS)) * N_SAMPLES)[:, None]
        self._noise_at = 0 if self.noise_table else self.noise_block
        self._scratch: tuple | None = None

    @property
    def trials(self) -> int:
        return len(self.seeds)

    def reset(self) -> FieldState:
        self._rngs = [np.random.default_rng([int(s), 0xD9F]) for s in self.seeds]
        self._offsets = np.array([int(g.integers(NOISE_TABLE_SIZE)) for g in self._rngs], dtype=np.int64)
        self._noise_at = 0 if self.noise_table else self.noise_block
        return FieldState(np.full((len(FIELDS), self.trials, N_SAMPLES), self.params.h).transpose(1, 0, 2))

    def _add_noise(self, drive: np.ndarray, tmp: np.ndarray) -> None:
        """drive += (q/√Δt)·ξ, ξ (4, B, N) this step's draws of every trial."""
        if self.noise_table:
            # each trial reads its own stretch of the shared table, from its own random offset
            start = (self._offsets + self._noise_at * _PER_STEP) % NOISE_TABLE_SIZE
            self._noise_at += 1
            drive += noise_rows(self._noise_scale)[start + self._field_offsets]
            return
        if self._noise_at >= self.noise_block:
            for i, g in enumerate(self._rngs):
                g.standard_normal(out=self._noise[i])
            self._noise_at = 0
        xi = self._noise[:, self._noise_at].transpose(1, 0, 2)
        self._noise_at += 1
        drive += np.multiply(xi, self._noise_scale, out=tmp)

    def _work(self, b: int) -> tuple:
        # preallocated scratch arrays: large temporaries cost more (allocation, page faults) than
        # the arithmetic on them
        if self._scratch is None or self._scratch[0].shape[1] != b:
            shape = (len(FIELDS), b, N_SAMPLES)
            products = [np.empty((len(s.targets), b, N_SAMPLES)) for s in self._sources]
            self._scratch = (np.empty(shape), np.empty(shape), products, np.empty((b, N_SAMPLES)))
        return self._scratch

    def _add_inputs(self, u: np.ndarray, drive: np.ndarray) -> None:
        """drive += every field's lateral and coupling input, from the outputs g(u) (4, B, N).

        Outputs and weights lie on a 2**-20 grid and every partial sum stays below 2**13, so each
        product and sum is exact in float64: the BLAS product gives the same bits whatever its
        summation order, hence whatever the batch size (a rounding of 1e-6 at most, far below the
        noise). For the same reason the products may skip samples whose output is exactly 0 in
        every trial of the batch: most of a field is at rest."""
        p = self.active
        b = u.shape[1]
        q, _, products, acc = self._work(b)
        sparse = b >= SPARSE_OUTPUT_MIN_TRIALS
        if sparse:
            awake = u.max(axis=1) > self._rest  # (4, N): some trial may have a nonzero output there
        else:
            _quantised_output(u, p.beta, p.theta, q)
        done = []
        for s, prod in zip(self._sources, products, strict=True):
            live = np.flatnonzero(awake[s.index] if sparse else q[s.index].any(axis=0))
            done.append(live.size > 0)
            if not live.size:
                continue
            if sparse:
                src = u[s.index][:, live]  # a copy (fancy index), computed in place
                _quantised_output(src, p.beta, p.theta, src)
            else:
                src = q[s.index] if live.size > N_SAMPLES // 2 else q[s.index][:, live]
            m = s.matrices if src.shape[1] == N_SAMPLES else s.matrices[:, live]
            np.matmul(src, m, out=prod)  # (B, L) @ (T, L, N) -> (T, B, N)
        for ti, blocks in self._into.items():
            parts = [products[k][j] for k, j in blocks if done[k]]
            if len(parts) == 1:
                drive[ti] += parts[0]
            elif parts:  # the exact sum of the inputs first, then one rounding into the drive
                np.add(parts[0], parts[1], out=acc)
                for part in parts[2:]:
                    acc += part
                drive[ti] += acc

    def step(self, state: FieldState, stimuli: np.ndarray) -> FieldState:
        """One Euler step: ``stimuli`` (B, 4, N) are the external inputs of this step."""
        p = self.active
        u = state.u.transpose(1, 0, 2)  # (4, B, N): contiguous for states made here
        _, drive, _, _ = self._work(u.shape[1])
        np.subtract(p.h, u, out=drive)  # −u + h
        drive += stimuli.transpose(1, 0, 2)
        self._add_inputs(u, drive)
        if p.q:
            self._add_noise(drive, self._scratch[0])
        drive *= self.dt_ms / p.tau_ms
        return FieldState((u + drive).transpose(1, 0, 2), state.steps + 1)

    def output(self, state: FieldState) -> np.ndarray:
        return sigmoid(state.u, self.active.beta, self.active.theta)


# -- reading the fields ---------------------------------------------------------------------


def hand_amplitude(d_m: np.ndarray, params: DnfParams | None = None) -> np.ndarray:
    """The AOL input's amplitude at the hand's distance ``d_m`` (m) from the line of objects.

    ``inverse`` (the code, and the default without ``params``): 1 / max(d, 0.01), up to 100.
    ``sigmoid`` (the paper's Eq. 5, σ(−d)): ``hand_gain`` · σ(−d / ``hand_length_m``). Eq. 5 with d
    in metres would give 0.38–0.5 over the whole table, never enough to lift the AOL from its
    resting level h = −5; the scaling is ours: gain 20 (10 with the hand on the line) and length
    0.15 m put the input at 4.2 at 0.2 m, where the code's 1/d gives 5, so both presets see the
    hand at about the same distance. It was set from that comparison, not from any result."""
    d = np.asarray(d_m, dtype=np.float64)
    if params is None or params.hand_input == "inverse":
        return 1.0 / np.maximum(d, 0.01)
    if params.hand_input == "sigmoid":
        return params.hand_gain / (1.0 + np.exp(d / params.hand_length_m))
    raise ValueError(f"unknown hand input {params.hand_input!r}; known: inverse, sigmoid")


def hand_stimulus(
    hand_xyz: np.ndarray, line_x: float, table_z: float, sigma: float = 4.0, params: DnfParams | None = None
) -> np.ndarray:
    """The AOL's input (..., N) from hand positions (..., 3) in m: a Gaussian (σ in samples) at
    p = (y + 0.25) / 0.5 · 50 cm, of amplitude ``hand_amplitude(d, params)``, d (m) the hand's
    distance from the line of objects (x = ``line_x``, z = ``table_z``)."""
    h = np.asarray(hand_xyz, dtype=np.float64)
    p = (h[..., 1] + 0.25) / 0.5 * LENGTH_CM
    d = np.sqrt((h[..., 0] - line_x) ** 2 + (h[..., 2] - table_z) ** 2)
    return gauss_stimulus(p, sigma, hand_amplitude(d, params))


def object_stimulus(present: np.ndarray, slots_cm: np.ndarray, params: DnfParams) -> np.ndarray:
    """The ORL's input (..., N): one Gaussian per object at its slot, amplitude 5 when present, 0 gone."""
    amp = np.where(np.asarray(present, dtype=bool), params.object_amplitude, 0.0)
    return gauss_stimulus(np.asarray(slots_cm)[None, :], params.object_sigma, amp).sum(axis=-2)


def target_object(u_ael: np.ndarray, slots_cm: np.ndarray, threshold: float) -> np.ndarray:
    """The robot's target (...,): the object slot nearest to the centroid of the AEL samples with
    u > ``threshold``; −1 when none exceeds it."""
    x = sample_positions()
    above = u_ael > threshold
    n = above.sum(axis=-1)
    centroid = (above * x).sum(axis=-1) / np.maximum(n, 1)
    nearest = np.abs(centroid[..., None] - np.asarray(slots_cm)).argmin(axis=-1)
    return np.where(n > 0, nearest, -1)


def inferred_object(u_asl: np.ndarray, out_asl: np.ndarray, slots_cm: np.ndarray) -> np.ndarray:
    """Probabilities (..., G) over the objects from the ASL: the supra-threshold output mass in each
    object's half-way window (±6.25 cm), normalised; NaN where no ASL sample is above threshold."""
    x = sample_positions()
    slots = np.asarray(slots_cm, dtype=np.float64)
    nearest = np.abs(x[:, None] - slots[None, :]).argmin(axis=1)  # (N,) object of each sample
    near = np.abs(x[:, None] - slots[None, :]).min(axis=1) <= 6.25
    mass = np.where(u_asl > 0, out_asl, 0.0)
    per = np.stack([(mass * ((nearest == g) & near)).sum(axis=-1) for g in range(len(slots))], axis=-1)
    total = per.sum(axis=-1, keepdims=True)
    return np.where(total > 0, per / np.where(total > 0, total, 1.0), np.nan)
