"""The synthetic participant of the co-manipulation study: pushes toward its intended target.

The model (per call, at whatever rate it is called: 1 kHz in ``synthesize``, the control rate
in closed loop):

- It watches the displayed target (the world's ``task/target`` stream) and adopts a change
  ``delay_s`` later (the reaction delay, about 160 ms). The first target plans a minimum-jerk
  movement of a virtual point from where the box is to the target, lasting
  ``distance / speed_m_s`` (at least 0.6 s); a later one superposes a second minimum-jerk
  movement from the previous target to the new one, starting then (Flash & Henis 1991, as
  in the reaching scenario), so a change of mind bends the movement instead of stopping it.
  The plan's clock runs at ``1 / (1 + (e / lag_m)^2)`` of real time for a tracking error
  ``e = |x_v - x|``: the person waits for a box that lags (one held back by the robot).
- Its arm is an impedance around that virtual point: ``F = K (x_v - x) + B (v_v - v) + I``,
  with an integral ``I`` (gain ``integral``, capped at half the force limit, reset when a new
  target is adopted) so that a resisting robot is eventually overcome, ``|F|`` capped at
  ``force_max_n``, and the force reaching the handle through a first-order lag
  (``muscle_tau_s``: muscles cannot change force at once).
- Noise: an AR(1) force tremor (std ``noise_n``, time constant ``noise_tau_s``) on fx, fy,
  half of it on fz; a vertical force ``lift_n`` (its share of holding the box up); a wrist
  yaw torque tremor (std ``wrist_noise_nm``).

The model's own state (adopted target, the box position when it was adopted) is what the
world turns into ground truth. Parameters vary by participant: ``participant_params`` draws
them from the participant number and the seed, so trials of one person look alike.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import NamedTuple

import numpy as np

from replay.pipelines.base import Context, Observation

_NOISE_BLOCK = 2048  # normal draws fetched from the generator at a time (4 per call)


@dataclass(frozen=True)
class HumanParams:
    delay_s: float  # reaction delay to a change of the displayed target (s)
    stiffness: float  # arm stiffness K (N/m)
    damping: float  # arm damping B (N·s/m)
    integral: float  # integral gain (N/(m·s))
    force_max_n: float  # limit of the planar force (N)
    speed_m_s: float  # mean speed of a planned movement (m/s)
    noise_n: float  # force tremor std (N)
    noise_tau_s: float  # its time constant (s)
    lift_n: float  # vertical force on the handle (N, up)
    wrist_noise_nm: float  # wrist yaw torque std (N·m)
    muscle_tau_s: float  # the force's first-order lag (s)
    lag_m: float  # the tracking error at which the plan slows to half speed (m)

    def to_json(self) -> dict:
        return asdict(self)


def participant_params(participant: int, seed: int = 0) -> HumanParams:
    """One synthetic participant's parameters, seeded by participant and seed."""
    rng = np.random.default_rng([seed, participant, 0xC0DA])
    return HumanParams(
        delay_s=float(np.clip(rng.normal(0.16, 0.025), 0.11, 0.23)),
        stiffness=float(rng.uniform(250.0, 450.0)),
        damping=float(rng.uniform(15.0, 35.0)),
        integral=float(rng.uniform(150.0, 400.0)),
        force_max_n=float(rng.uniform(30.0, 50.0)),
        speed_m_s=float(rng.uniform(0.10, 0.18)),
        noise_n=float(rng.uniform(0.3, 1.0)),
        noise_tau_s=float(rng.uniform(0.04, 0.10)),
        lift_n=float(rng.uniform(2.0, 8.0)),
        wrist_noise_nm=float(rng.uniform(0.02, 0.08)),
        muscle_tau_s=float(rng.uniform(0.03, 0.06)),
        lag_m=float(rng.uniform(0.04, 0.07)),
    )


class HumanAction(NamedTuple):
    """What the human does this step: the force on its handle and its current intention."""

    fx: float  # N, world frame
    fy: float
    fz: float
    tz: float  # wrist yaw torque (N·m)
    target: int  # index of the intended target in the world's location names, -1 for none
    origin_x: float  # where the box was when that target was adopted (m)
    origin_y: float


class ComanipHuman:
    """A synthetic participant (the ``HumanModel`` protocol); state after ``reset``."""

    def __init__(self, params: HumanParams, locations: dict[str, tuple[float, ...]]) -> None:
        self.params = params
        self.names = tuple(sorted(locations))
        self.xy = [(float(locations[n][0]), float(locations[n][1])) for n in self.names]

    def reset(self, ctx: Context) -> None:
        self.rng = ctx.rng
        self._noise: list[float] = []
        self._k = 0
        self.seen = -1  # the displayed target last seen
        self.pending: list[tuple[int, int]] = []  # (adopt at t_ns, target)
        self.target = -1
        self.ox = self.oy = 0.0  # the box position when the current target was adopted
        self.bx = self.by = 0.0  # the plan: a base point plus minimum-jerk parts
        self.parts: list[list[float]] = []  # [dx, dy, phase 0..1, duration s]
        self.rate = 1.0  # the plan's clock rate
        self.ix = self.iy = 0.0  # the integral term (N)
        self.n = [0.0, 0.0, 0.0, 0.0]  # AR(1) noise state: fx, fy, fz, tz
        self.fx = self.fy = 0.0  # the force at the handle, after the muscle lag (N)
        self.t_last: int | None = None
        self._dt = -1.0  # the step the coefficients below are for
        self._coef = (0.0, 0.0, 0.0)  # noise AR(1) a, its innovation scale, the muscle lag's gain

    def _coefficients(self, dt: float) -> tuple[float, float, float]:
        """The AR(1) and muscle-lag coefficients for a step of ``dt`` s (kept: steps are even)."""
        if dt != self._dt:
            p = self.params
            a = math.exp(-dt / p.noise_tau_s)
            self._dt, self._coef = dt, (a, math.sqrt(1.0 - a * a), 1.0 - math.exp(-dt / p.muscle_tau_s))
        return self._coef

    def _normals(self) -> list[float]:
        if self._k + 4 > len(self._noise):
            self._noise = self.rng.standard_normal(_NOISE_BLOCK).tolist()
            self._k = 0
        k = self._k
        self._k = k + 4
        return self._noise[k : k + 4]

    def act(self, t_ns: int, obs: Observation) -> HumanAction:
        v = obs.values
        pose, twist = v["object/pose"], v["object/twist"]
        return self.respond(
            t_ns, float(pose[0]), float(pose[1]), float(twist[0]), float(twist[1]), int(v["task/target"][3])
        )

    def respond(self, t_ns: int, x: float, y: float, vx: float, vy: float, shown: int) -> HumanAction:
        """The action at ``t_ns`` given the box's position and velocity and the displayed target."""
        p = self.params
        dt = 0.0 if self.t_last is None else (t_ns - self.t_last) * 1e-9
        self.t_last = t_ns
        if shown != self.seen:
            self.seen = shown
            self.pending.append((t_ns + int(round(p.delay_s * 1e9)), shown))
        while self.pending and self.pending[0][0] <= t_ns:
            self._adopt(self.pending.pop(0)[1], t_ns, x, y)
        w = self._normals()
        n = self.n
        if dt > 0.0:
            a, c, g = self._coefficients(dt)
            n[0] = a * n[0] + c * p.noise_n * w[0]
            n[1] = a * n[1] + c * p.noise_n * w[1]
            n[2] = a * n[2] + c * 0.5 * p.noise_n * w[2]
            n[3] = a * n[3] + c * p.wrist_noise_nm * w[3]
        fx = fy = 0.0  # the force the arm is asked for
        if self.target >= 0:
            px, py, pvx, pvy = self.bx, self.by, 0.0, 0.0
            done = 0
            rate = self.rate
            for part in self.parts:
                dx, dy, tau, dur = part
                tau = part[2] = min(1.0, tau + rate * dt / dur)
                if tau >= 1.0:
                    px, py = px + dx, py + dy
                    done += 1
                    continue
                s = tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau)
                sd = rate * 30.0 * tau * tau * (1.0 - tau) * (1.0 - tau) / dur
                px, py, pvx, pvy = px + dx * s, py + dy * s, pvx + dx * sd, pvy + dy * sd
            if done == len(self.parts):  # every part is over: fold them into the base
                self.bx, self.by, self.parts = px, py, []
            ex, ey = px - x, py - y
            lag = (ex * ex + ey * ey) / (p.lag_m * p.lag_m)
            self.rate = 1.0 / (1.0 + lag)
            cap = 0.5 * p.force_max_n
            self.ix = min(cap, max(-cap, self.ix + p.integral * ex * dt))
            self.iy = min(cap, max(-cap, self.iy + p.integral * ey * dt))
            fx = p.stiffness * ex + p.damping * (pvx - vx) + self.ix
            fy = p.stiffness * ey + p.damping * (pvy - vy) + self.iy
            f = math.hypot(fx, fy)
            if f > p.force_max_n:
                fx, fy = fx * p.force_max_n / f, fy * p.force_max_n / f
        if dt > 0.0:
            self.fx += g * (fx - self.fx)
            self.fy += g * (fy - self.fy)
        return HumanAction(
            self.fx + n[0], self.fy + n[1], p.lift_n + n[2], n[3], self.target, self.ox, self.oy
        )

    def _adopt(self, target: int, t_ns: int, x: float, y: float) -> None:
        previous, self.target = self.target, target
        self.ix = self.iy = 0.0
        if target < 0:
            return
        gx, gy = self.xy[target]
        self.ox, self.oy = x, y
        if previous < 0:  # from where the box is
            self.bx, self.by, self.parts = x, y, []
            sx, sy = x, y
        else:  # from the previous target, superposed on the movement there
            sx, sy = self.xy[previous]
        dx, dy = gx - sx, gy - sy
        self.parts.append([dx, dy, 0.0, max(0.6, math.hypot(dx, dy) / self.params.speed_m_s)])
