"""The co-manipulation robot's controller core: admittance, direction estimation, an attractive
potential field and conflict handling, in plain float arithmetic for the planar case.

Modelling choice (the contract of issue #5). The robot renders the box as an admittance per
translational axis, ``Y(s) = 1 / (m_A s + b_A)``:

    m_A dv/dt = F_H + F_R - b_A v,        m_A = 3.25 kg, b_A = 60 N·s/m, 125 Hz

``b_A`` stands for the dissipation both partners work against; ``F_R`` is the robot's own
active force: the attractive field ``F_att = -grad U_att`` toward its target plus, while a
parking conflict is handled, the extra damping force ``-(b(t) - b_A) v``. Each tick is
integrated exactly for a force held over the tick (zero-order hold) with the total damping
``b(t)``: ``v' = a v + (1 - a) (F_H + F_att) / b`` with ``a = exp(-b dt / m_A)``; so the
step response is exactly that of ``1 / (m_A s + b)`` at the ticks and stays stable for any
``b``. The box moves in the horizontal plane: x and y are admittances, z and the rotations are
held (their commanded velocity is zero).

``U_att`` is quadratic within ``d* = f_att_max / k_att`` of the target and conic beyond
(``F_att = k_att (x_t - x)``, capped at ``f_att_max``, zero at the target).

Direction estimation: a buffer of the last ``buffer_s`` of the human force (20 samples at
8 ms). When the mean absolute deviation ``mean |f_i - mean f|`` is below ``mad_max_n`` and
the mean is at least ``f_min_n`` long, its direction is the human's intended direction and
the robot's target is where the ray from the box along it meets the workspace boundary.

Conflict handling (``resolve``), armed ``settle_s`` after the attractive field reached full
strength (before that the robot hardly pushes, and any pair of forces looks like a conflict
to the features): on CD the attractive force ramps to zero over ``ramp_s``,
the robot follows passively (no target) and re-estimates from a fresh buffer; on CP it ramps
the attractive force to zero and the damping up to ``b_cp`` (so the box stops where the human
brakes) and restores ``b_A`` once the box is ``restore_m`` away from where it came to rest.
Without ``resolve`` (unyielding) the robot keeps its target: a target given by the scenario
for the whole trial (from the moment the human starts pushing), an estimated one until the box
arrives there (``arrive_m``).

Every tick runs the same Python code on the step-by-step and the vectorised (batch) paths,
so both give the same numbers bit for bit.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

M_A = 3.25  # kg
B_A = 60.0  # N·s/m
#: The default workspace boundary (x_min, x_max, y_min, y_max; m, UR5 base frame): the same
#: rectangle as ``replay/studies/comanipulation/layout.toml`` (a test checks it).
DEFAULT_WORKSPACE = (0.30, 0.80, -0.40, 0.40)
WH, CD, CP = 0, 1, 2  # indices into PATTERNS = ("WH", "CD", "CP")


@dataclass(frozen=True)
class ControllerParams:
    m_a: float = M_A  # rendered mass (kg)
    b_a: float = B_A  # rendered damping (N·s/m)
    k_att: float = 40.0  # attractive field stiffness (N/m)
    f_att_max: float = 6.0  # attractive force cap (N)
    ramp_s: float = 0.3  # ramps of the attractive force and the damping (s)
    b_cp: float = 240.0  # damping while a parking conflict is handled (N·s/m)
    restore_m: float = 0.05  # distance that restores b_A after a parking conflict (m)
    buffer_s: float = 0.16  # direction estimation buffer (s)
    mad_max_n: float = 1.5  # mean absolute deviation threshold of the buffered forces (N)
    f_min_n: float = 3.0  # least mean force that has a direction (N)
    arrive_m: float = 0.03  # an unyielding robot's estimated target is reached this close (m)
    settle_s: float = 0.15  # conflicts are acted on this long after the field is at full strength (s)


def admittance_step(v: float, f: float, m: float, b: float, dt: float) -> float:
    """One tick of ``m dv/dt = f - b v`` with ``f`` held over the tick (exact)."""
    a = math.exp(-b * dt / m)
    return a * v + (1.0 - a) * f / b


def attractive_force(x: float, y: float, tx: float, ty: float, k: float, f_max: float) -> tuple[float, float]:
    """``-grad U_att`` at (x, y) for a target (tx, ty): ``k (t - x)`` capped at ``f_max``."""
    dx, dy = tx - x, ty - y
    d = math.hypot(dx, dy)
    if k * d <= f_max:
        return k * dx, k * dy
    s = f_max / d
    return s * dx, s * dy


def attractive_potential(x: float, y: float, tx: float, ty: float, k: float, f_max: float) -> float:
    """``U_att`` (J): quadratic within ``d* = f_max / k``, conic beyond, zero at the target."""
    d = math.hypot(tx - x, ty - y)
    d_star = f_max / k
    return 0.5 * k * d * d if d <= d_star else f_max * d - 0.5 * k * d_star * d_star


def ray_to_boundary(
    x: float, y: float, ux: float, uy: float, workspace: tuple[float, float, float, float]
) -> tuple[float, float]:
    """Where the ray from (x, y) along (ux, uy) leaves the workspace rectangle.

    A start outside the rectangle is first moved onto it (clamped)."""
    x0, x1, y0, y1 = workspace
    x = min(x1, max(x0, x))
    y = min(y1, max(y0, y))
    t = math.inf
    if ux > 0.0:
        t = (x1 - x) / ux
    elif ux < 0.0:
        t = (x0 - x) / ux
    if uy > 0.0:
        t = min(t, (y1 - y) / uy)
    elif uy < 0.0:
        t = min(t, (y0 - y) / uy)
    if t == math.inf:
        return x, y
    return min(x1, max(x0, x + t * ux)), min(y1, max(y0, y + t * uy))


class DirectionEstimator:
    """The human's intended direction from the last ``n`` force samples, or None when unsure."""

    def __init__(self, n: int, mad_max_n: float, f_min_n: float) -> None:
        self.n, self.mad_max_n, self.f_min_n = n, mad_max_n, f_min_n
        self.bx: deque[float] = deque(maxlen=n)
        self.by: deque[float] = deque(maxlen=n)

    def clear(self) -> None:
        self.bx.clear()
        self.by.clear()

    def push(self, fx: float, fy: float) -> None:
        self.bx.append(fx)
        self.by.append(fy)

    def estimate(self) -> tuple[float, float] | None:
        """The unit mean direction when the buffer is full, steady (MAD) and strong enough."""
        n = self.n
        if len(self.bx) < n:
            return None
        mx, my = sum(self.bx) / n, sum(self.by) / n
        m = math.hypot(mx, my)
        if m < self.f_min_n:  # checked first: the deviation costs a pass over the buffer
            return None
        mad = sum(map(math.hypot, [f - mx for f in self.bx], [f - my for f in self.by])) / n
        if mad >= self.mad_max_n:
            return None
        return mx / m, my / m


class ConflictController:
    """The state machine of one robot mode, ticked with floats; state after ``reset``.

    ``estimate``: the robot looks for a target in the human's push (all modes but passive).
    ``resolve``: it handles conflicts (the classifier modes). ``fixed_target``: a target for
    the whole trial (the training robot), which it starts toward once the human pushes with
    ``f_min_n``. ``mode`` is one of "passive", "wait" (a fixed target, the human has not
    started), "idle" (no target, following), "lead", "yield-cd", "yield-cp", "hold-cp".
    """

    def __init__(
        self,
        params: ControllerParams,
        dt: float,
        estimate: bool,
        resolve: bool,
        workspace: tuple[float, float, float, float] = DEFAULT_WORKSPACE,
        fixed_target: tuple[float, float] | None = None,
    ) -> None:
        self.p, self.dt, self.estimate, self.resolve = params, dt, estimate, resolve
        self.workspace = workspace
        self.fixed_target = fixed_target
        self.settle_ticks = int(round(params.settle_s / dt))
        self.estimator = DirectionEstimator(
            max(1, int(round(params.buffer_s / dt))), params.mad_max_n, params.f_min_n
        )
        self.reset()

    def reset(self) -> None:
        self.estimator.clear()
        self.vx = self.vy = 0.0
        self.gain = 0.0  # the attractive field's share, ramped 0..1
        self.full_ticks = 0  # ticks since the field reached full strength
        self.b = self.p.b_a
        self._b_zoh, self._zoh = math.nan, (0.0, 0.0)  # the damping the coefficients are for
        self.anchor = (0.0, 0.0)
        self.target: tuple[float, float] | None = self.fixed_target
        if self.fixed_target is not None:
            self.mode = "wait"
        else:
            self.mode = "idle" if self.estimate else "passive"

    def tick(
        self, fhx: float, fhy: float, x: float, y: float, pattern: int
    ) -> tuple[float, float, float, float]:
        """Advance one tick: returns (vx, vy) commanded and (frx, fry) = F_R (N)."""
        p = self.p
        self.estimator.push(fhx, fhy)
        mode = self.mode
        if mode == "wait" and math.hypot(fhx, fhy) >= p.f_min_n:
            mode = "lead"  # the human has started: so does the robot
        if mode == "lead":
            armed = self.resolve and self.full_ticks >= self.settle_ticks
            if armed and pattern == CD:
                mode = "yield-cd"
            elif armed and pattern == CP:
                mode = "yield-cp"
            elif (
                self.fixed_target is None
                and not self.resolve
                and math.hypot(self.target[0] - x, self.target[1] - y) < p.arrive_m
            ):
                mode, self.target, self.gain = "idle", None, 0.0
                self.estimator.clear()
        if mode == "idle":
            u = self.estimator.estimate()
            if u is not None:
                self.target = ray_to_boundary(x, y, u[0], u[1], self.workspace)
                mode = "lead"
        step = self.dt / p.ramp_s
        if mode == "lead":
            self.gain = min(1.0, self.gain + step)
            self.full_ticks = self.full_ticks + 1 if self.gain == 1.0 else 0
        elif mode == "yield-cd" or mode == "yield-cp":
            self.gain = max(0.0, self.gain - step)
            if self.gain == 0.0:
                self.target = None
                self.estimator.clear()
                if mode == "yield-cd":
                    mode = "idle"
                else:
                    mode, self.anchor = "hold-cp", (x, y)
        elif mode == "hold-cp" and math.hypot(x - self.anchor[0], y - self.anchor[1]) > p.restore_m:
            mode = "idle"
        # the damping ramps toward b_cp while a parking conflict is handled, back to b_A after
        b_goal = p.b_cp if (mode == "yield-cp" or mode == "hold-cp") else p.b_a
        db = (p.b_cp - p.b_a) * step
        if self.b < b_goal:
            self.b = min(b_goal, self.b + db)
        elif self.b > b_goal:
            self.b = max(b_goal, self.b - db)
        self.mode = mode
        fax = fay = 0.0
        if self.target is not None and self.gain > 0.0:
            fax, fay = attractive_force(x, y, self.target[0], self.target[1], p.k_att, p.f_att_max)
            fax, fay = self.gain * fax, self.gain * fay
        b = self.b
        extra = b - p.b_a
        frx, fry = fax - extra * self.vx, fay - extra * self.vy
        if b != self._b_zoh:  # the update's coefficients change only with the damping
            a = math.exp(-b * self.dt / p.m_a)
            self._b_zoh, self._zoh = b, (a, (1.0 - a) / b)
        a, c = self._zoh
        self.vx = a * self.vx + c * (fhx + fax)
        self.vy = a * self.vy + c * (fhy + fay)
        return self.vx, self.vy, frx, fry
