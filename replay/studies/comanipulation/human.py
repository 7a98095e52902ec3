"""The synthetic participant of the co-manipulation study: a person who re-plans from where
the box is, accepts help, and adapts to the robot across trials.

The model (per call, at whatever rate it is called: 1 kHz in ``synthesize``, the control rate
in closed loop), all in the world frame, in the horizontal plane (x, y):

- Perception and reaction. The person sees the box's position and velocity ``delay_s`` late
  (a visuomotor feedback delay of 100-200 ms; Meyer et al. 1988 take corrective sub-movements
  to start after such a delay) and propagates that delayed state forward to now with its own
  planned acceleration (a forward model: Miall & Wolpert 1996). It adopts a change of the
  displayed target ``delay_s`` after it appears.
- Planning (minimum intervention: Todorov & Jordan 2002; re-planned minimum jerk: Hoff &
  Arbib 1993). Each call the person plans a minimum-jerk movement from the *perceived current*
  state to its aim point, with the time left ``tau`` until the movement's planned end, and
  applies the plan's jerk to its planned acceleration ``a_p``:
  ``j = -60 (x - g) / tau^3 - 36 v / tau^2 - 9 a_p / tau`` (``tau`` at least ``TAU_MIN_S``).
  Nothing pulls the box back onto an old trajectory: a box that a robot has carried ahead is
  simply closer, so less force is planned (help is accepted); a box held back needs more.
- Effort against time. A movement's duration is ``distance / speed_m_s`` (at least 0.6 s).
  When the force the plan asks for exceeds what the same movement needs with the passive
  robot (``comfort_n``, computed from the minimum-jerk profile and the robot's rendered mass
  and damping: the baseline condition), the plan's clock runs at ``comfort / |F|`` of real time:
  against resistance the person becomes slower rather than pushing ever harder (the cost of
  effort in optimal feedback control; Todorov & Jordan 2002).
- Force. A feed-forward force through the person's internal model of the load (the passive
  robot's rendered mass and damping, ``M_HAT_KG`` and ``B_HAT_NS_M``: calibrated on the baseline
  condition), ``F_ff = M a_p + B v``, plus the arm's impedance ``K (x_ref - x) + D (v_ref - v)``,
  whose stiffness is the posture value ``stiffness`` at rest and a fraction ``move_fraction`` of
  it during a movement (Gomi & Kawato 1997). During a movement ``x_ref`` is the forward model's
  prediction (the impedance resists only what the person did not expect); at rest it is the
  aim point. ``|F|`` is capped at ``force_max_n`` and reaches the handle through a first-order
  muscle lag ``muscle_tau_s``.
- Corrective sub-movements (Meyer et al. 1988). The primary movement aims at the target plus an
  endpoint error (std ``aim_error`` times the distance, drawn per movement); when its planned
  time is over and the box is more than ``CORRECT_M`` from the target, a corrective movement
  to the target starts ``delay_s`` later.
- Adaptation across trials (Shadmehr & Mussa-Ivaldi 1994; the two-state model of Smith et al.
  2006). The person compensates a share ``c`` of the partner's force it feels (its internal
  model's residual ``M a + B v - F_own``, perceived late and low-passed): ``-c F_partner`` is
  added to the feed-forward. ``c`` is the two-state model's output after the person's earlier
  exposures (one per sub-task of its earlier trials of the block), fixed within a trial: it is
  a function of the trial number, not learned within a trial.
- Noise: an AR(1) force tremor (std ``noise_n``, time constant ``noise_tau_s``) on fx, fy, half
  of it on fz; a vertical force ``lift_n`` (its share of holding the box up); a wrist yaw torque
  tremor (std ``wrist_noise_nm``).

The model's own state (adopted target, the box position when it was adopted) is what the
world turns into ground truth. Parameters vary by participant: ``participant_params`` draws
them from the participant number, the seed and the cohort (training and testing participants
are different people), so trials of one person look alike.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import asdict, dataclass, replace
from typing import NamedTuple

import numpy as np

from replay.pipelines.admittance import B_A, M_A
from replay.pipelines.base import Context, Observation

_NOISE_BLOCK = 2048  # normal draws fetched from the generator at a time (4 per call)

M_HAT_KG = M_A  # the person's internal model of the load: the passive robot's rendered mass
B_HAT_NS_M = B_A  # ... and damping (calibrated on the baseline, passive, condition)
TAU_MIN_S = 0.3  # the shortest time-to-go a re-plan uses (s): holding re-plans over it
MIN_MOVE_S = 0.6  # the shortest planned movement (s)
CORRECT_M = 0.02  # a primary movement ending farther than this from the target is corrected (m)
PARTNER_LOWPASS_S = 0.1  # the time constant of the felt partner force (s)
#: Smith et al. (2006) two-state model, their fitted retention (A) and learning (B) rates per
#: exposure: fast A_f = 0.92, B_f = 0.03; slow A_s = 0.996, B_s = 0.004.
TWO_STATE = (0.92, 0.03, 0.996, 0.004)
EXPOSURES_PER_TRIAL = {"training": 1, "testing": 4}  # one per (sub-)task: a reach each

#: The partner knobs of a sensitivity grid: multipliers of the population values (1.0 = default).
PARTNER_KNOBS: dict[str, str] = {
    "adaptation": "multiplies the two-state model's learning rates B_f, B_s (per exposure; "
    "Smith et al. 2006: 0.03, 0.004)",
    "stiffness": "multiplies the arm's posture stiffness (N/m; Mussa-Ivaldi et al. 1985 range "
    "300-600) and so its movement stiffness (Gomi & Kawato 1997)",
    "reaction": "multiplies the feedback and correction delay (s; 100-200 ms, Meyer et al. 1988)",
}


def check_partner(partner: dict[str, float] | None) -> dict[str, float]:
    """The partner overrides as floats; ValueError for an unknown knob or a value not > 0."""
    out: dict[str, float] = {}
    for k, v in (partner or {}).items():
        if k not in PARTNER_KNOBS:
            raise ValueError(
                f"unknown comanipulation partner knob {k!r}; allowed: {', '.join(sorted(PARTNER_KNOBS))}"
            )
        f = float(v)
        if not (f > 0.0 and math.isfinite(f)):
            raise ValueError(f"comanipulation partner knob {k!r} is a positive multiplier, not {v!r}")
        out[k] = f
    return out


@dataclass(frozen=True)
class HumanParams:
    delay_s: float  # feedback and reaction delay (s)
    stiffness: float  # the arm's posture stiffness K (N/m)
    move_fraction: float  # movement stiffness as a share of the posture value
    damping: float  # the arm's damping D (N·s/m)
    force_max_n: float  # limit of the planar force (N)
    speed_m_s: float  # mean speed of a planned movement (m/s)
    aim_error: float  # a primary movement's endpoint error std, a share of its distance
    noise_n: float  # force tremor std (N)
    noise_tau_s: float  # its time constant (s)
    lift_n: float  # vertical force on the handle (N, up)
    wrist_noise_nm: float  # wrist yaw torque std (N·m)
    muscle_tau_s: float  # the force's first-order lag (s)
    learn_rate: float = 1.0  # multiplier of the two-state model's learning rates

    def to_json(self) -> dict:
        return asdict(self)


def participant_params(
    participant: int, seed: int = 0, cohort: str = "training", partner: dict[str, float] | None = None
) -> HumanParams:
    """One synthetic participant's parameters, seeded by participant, seed and cohort
    ("training" or "testing": the study's 8 training and 20 test participants are different
    people), with the ``partner`` multipliers (see ``PARTNER_KNOBS``) applied."""
    knobs = check_partner(partner)
    tag = 0 if cohort == "training" else 1
    rng = np.random.default_rng([seed, participant, 0xC0DA, tag])
    p = HumanParams(
        # visuomotor feedback / correction delay: 100-200 ms (Meyer et al. 1988), mean 160 ms
        delay_s=float(np.clip(rng.normal(0.16, 0.025), 0.11, 0.21)),
        # posture hand stiffness of a few hundred N/m (Mussa-Ivaldi, Hogan & Bizzi 1985)
        stiffness=float(rng.uniform(300.0, 600.0)),
        # stiffness during movement a fraction of the posture value (Gomi & Kawato 1997)
        move_fraction=float(rng.uniform(0.25, 0.5)),
        # hand viscosity of the order of 10-25 N·s/m (Tsuji et al. 1995)
        damping=float(rng.uniform(10.0, 25.0)),
        force_max_n=float(rng.uniform(30.0, 50.0)),  # ours: never reached with the passive robot
        # calibrated on the baseline only: with the passive robot, 6 test participants x Ts-S1..S5
        # take 48.4 s a trial on average (the study's passive mode: 47.44 s)
        speed_m_s=float(rng.uniform(0.04, 0.075)),
        aim_error=float(rng.uniform(0.03, 0.06)),  # ours: endpoint errors of a few % of the distance
        noise_n=float(rng.uniform(0.3, 1.0)),  # ours: physiological tremor of under 1 N
        noise_tau_s=float(rng.uniform(0.04, 0.10)),
        lift_n=float(rng.uniform(2.0, 8.0)),  # ours: a share of the 24.5 N box weight
        wrist_noise_nm=float(rng.uniform(0.02, 0.08)),
        muscle_tau_s=float(rng.uniform(0.03, 0.06)),  # ours: force rise times of tens of ms
    )
    return replace(
        p,
        delay_s=p.delay_s * knobs.get("reaction", 1.0),
        stiffness=p.stiffness * knobs.get("stiffness", 1.0),
        learn_rate=knobs.get("adaptation", 1.0),
    )


def adaptation_state(exposures: int, learn_rate: float = 1.0) -> float:
    """The two-state model's output (the share of a constant partner force compensated) after
    ``exposures`` exposures to it (Smith et al. 2006), with the learning rates times
    ``learn_rate``; at most 1."""
    af, bf, as_, bs = TWO_STATE
    bf, bs = bf * learn_rate, bs * learn_rate
    xf = xs = 0.0
    for _ in range(max(0, int(exposures))):
        e = 1.0 - (xf + xs)
        xf, xs = af * xf + bf * e, as_ * xs + bs * e
    return min(1.0, xf + xs)


#: the state ``ComanipHuman.snapshot`` takes and ``reset`` restores from ``resume``
RESUMED = (
    "seen", "pending", "target", "ox", "oy", "gx", "gy", "t_left", "comfort", "correct_at", "corrected",
    "ax", "ay", "history", "seen_state", "prev_seen", "px", "py", "n", "fx", "fy", "ffx", "ffy", "t_last",
)  # fmt: skip


def _copied(value: object) -> object:
    """A copy of a state value that the person mutates in place (its lists and deque)."""
    if isinstance(value, deque):
        return deque(value)
    return list(value) if isinstance(value, list) else value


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
    """A synthetic participant (the ``HumanModel`` protocol); state after ``reset``.

    ``compensation`` is the adaptation state ``c`` of this trial (see ``adaptation_state``).
    ``resume`` (a hand-over's person, ``replay.studies.comanipulation.handover``): the plan and
    perception state that ``snapshot`` took of a person replayed on a recording; ``reset`` then
    continues from it instead of from a person who has seen nothing (None: a fresh person).
    """

    def __init__(
        self,
        params: HumanParams,
        locations: dict[str, tuple[float, ...]],
        compensation: float = 0.0,
        resume: dict | None = None,
    ) -> None:
        self.params = params
        self.compensation = float(compensation)
        self.names = tuple(sorted(locations))
        self.xy = [(float(locations[n][0]), float(locations[n][1])) for n in self.names]
        self.resume = resume

    def reset(self, ctx: Context) -> None:
        # this trial's own generator: the run's generator mixed with the trial and participant,
        # so that two trials of one scenario (Ts trials t and t + 5) differ even under one seed
        meta = ctx.metadata or {}
        base = int(ctx.rng.integers(2**62))
        self.rng = np.random.default_rng(
            [base, int(meta.get("trial", 0)), int(meta.get("participant", 0)), 7]
        )
        self._noise: list[float] = []
        self._k = 0
        self.seen = -1  # the displayed target last seen
        self.pending: list[tuple[int, int]] = []  # (adopt at t_ns, target)
        self.target = -1
        self.ox = self.oy = 0.0  # the box position when the current target was adopted
        self.gx = self.gy = 0.0  # the aim point (the target plus the primary's endpoint error)
        self.t_left = 0.0  # the plan's time to go (s); <= 0: at rest
        self.comfort = 1.0  # the force the movement needs with the passive robot (N)
        self.correct_at: int | None = None  # when a corrective sub-movement starts (ns)
        self.corrected = True
        self.ax = self.ay = 0.0  # the planned acceleration (m/s^2)
        # (t, x, y, vx, vy, own fx, own fy): what the person perceives, delayed
        self.history: deque[tuple[int, float, float, float, float, float, float]] = deque()
        self.seen_state = (0.0, 0.0, 0.0, 0.0)  # the box as perceived (delayed)
        self.prev_seen: tuple[int, float, float] | None = None  # for the perceived acceleration
        self.px = self.py = 0.0  # the felt partner force, low-passed (N)
        self.n = [0.0, 0.0, 0.0, 0.0]  # AR(1) noise state: fx, fy, fz, tz
        self.fx = self.fy = 0.0  # the force at the handle, after the muscle lag (N)
        self.ffx = self.ffy = 0.0  # the force the arm is asked for (N)
        self.t_last: int | None = None
        self._dt = -1.0
        self._coef = (0.0, 0.0, 0.0, 0.0)
        if self.resume is not None:  # a hand-over: carry on from a replayed person's state
            for name, value in self.resume.items():
                setattr(self, name, _copied(value))

    def snapshot(self) -> dict:
        """The person's plan and perception state (the attributes ``reset`` sets, but the
        generator and its noise block), for ``resume``: what a hand-over continues from."""
        return {name: _copied(getattr(self, name)) for name in RESUMED}

    def _coefficients(self, dt: float) -> tuple[float, float, float, float]:
        """The AR(1), muscle-lag and partner low-pass coefficients for a step of ``dt`` s."""
        if dt != self._dt:
            p = self.params
            a = math.exp(-dt / p.noise_tau_s)
            self._dt = dt
            self._coef = (
                a,
                math.sqrt(1.0 - a * a),
                1.0 - math.exp(-dt / p.muscle_tau_s),
                1.0 - math.exp(-dt / PARTNER_LOWPASS_S),
            )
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

    def _perceive(self, t_ns: int, x: float, y: float, vx: float, vy: float, dt: float) -> None:
        """The box as seen ``delay_s`` ago, and the partner force felt then (low-passed)."""
        h = self.history
        h.append((t_ns, x, y, vx, vy, self.fx, self.fy))
        seen_t = t_ns - int(round(self.params.delay_s * 1e9))
        while len(h) > 1 and h[1][0] <= seen_t:
            h.popleft()
        t0, sx, sy, svx, svy, ofx, ofy = h[0]
        self.seen_state = (sx, sy, svx, svy)
        prev = self.prev_seen
        self.prev_seen = (t0, svx, svy)
        if prev is not None and t0 > prev[0] and dt > 0.0:
            # the partner force the internal model attributes: M a + B v - own force (all then)
            sdt = (t0 - prev[0]) * 1e-9
            fpx = M_HAT_KG * (svx - prev[1]) / sdt + B_HAT_NS_M * svx - ofx
            fpy = M_HAT_KG * (svy - prev[2]) / sdt + B_HAT_NS_M * svy - ofy
            g = self._coef[3]
            self.px += g * (fpx - self.px)
            self.py += g * (fpy - self.py)

    def respond(self, t_ns: int, x: float, y: float, vx: float, vy: float, shown: int) -> HumanAction:
        """The action at ``t_ns`` given the box's position and velocity and the displayed target."""
        p = self.params
        dt = 0.0 if self.t_last is None else (t_ns - self.t_last) * 1e-9
        self.t_last = t_ns
        if dt > 0.0:
            a, c, g, _ = self._coefficients(dt)
        self._perceive(t_ns, x, y, vx, vy, dt)
        if shown != self.seen:
            self.seen = shown
            self.pending.append((t_ns + int(round(p.delay_s * 1e9)), shown))
        while self.pending and self.pending[0][0] <= t_ns:
            self._adopt(self.pending.pop(0)[1], t_ns, x, y)
        w = self._normals()
        n = self.n
        if dt > 0.0:
            n[0] = a * n[0] + c * p.noise_n * w[0]
            n[1] = a * n[1] + c * p.noise_n * w[1]
            n[2] = a * n[2] + c * 0.5 * p.noise_n * w[2]
            n[3] = a * n[3] + c * p.wrist_noise_nm * w[3]
        fx = fy = 0.0
        if self.target >= 0:
            fx, fy = self._plan(t_ns, x, y, vx, vy, dt)
        if dt > 0.0:
            self.fx += g * (fx - self.fx)
            self.fy += g * (fy - self.fy)
        return HumanAction(
            self.fx + n[0], self.fy + n[1], p.lift_n + n[2], n[3], self.target, self.ox, self.oy
        )

    def _keep(self, moving: bool, *parts: tuple[float, float]) -> None:
        """What a partner fit keeps of each planned force (``replay.studies.comanipulation.fit``):
        nothing here. ``parts``: the feed-forward force (N), the position and velocity errors of the
        forward model (m, m/s), the aim (m), the box's position and velocity (m, m/s), and the
        planned acceleration before this tick's update (m/s²), each (x, y)."""

    def _plan(self, t_ns: int, x: float, y: float, vx: float, vy: float, dt: float) -> tuple[float, float]:
        """The force the arm is asked for: re-planned minimum jerk, impedance, compensation."""
        p = self.params
        sx, sy, svx, svy = self.seen_state
        d = p.delay_s
        # the forward model: the delayed state carried to now with the planned acceleration
        ex_x = sx + svx * d + 0.5 * self.ax * d * d
        ex_y = sy + svy * d + 0.5 * self.ay * d * d
        ev_x, ev_y = svx + self.ax * d, svy + self.ay * d
        moving = self.t_left > 0.0
        if not moving and not self.corrected:
            tx, ty = self.xy[self.target]
            if self.correct_at is None and math.hypot(ex_x - tx, ex_y - ty) > CORRECT_M:
                self.correct_at = t_ns + int(round(d * 1e9))  # a corrective sub-movement, later
            elif self.correct_at is None:
                self.corrected = True
            if self.correct_at is not None and t_ns >= self.correct_at:
                self._movement(tx, ty, ex_x, ex_y)
                self.corrected, self.correct_at, moving = True, None, True
        gx, gy = self.gx, self.gy
        # time to go: the plan's, or less where the box is already closer than the plan has it
        # at the person's own pace (a box carried ahead by a partner is not braked to schedule)
        tau = max(TAU_MIN_S, min(self.t_left, math.hypot(gx - ex_x, gy - ex_y) / p.speed_m_s))
        jx = -60.0 * (ex_x - gx) / tau**3 - 36.0 * ev_x / tau**2 - 9.0 * self.ax / tau
        jy = -60.0 * (ex_y - gy) / tau**3 - 36.0 * ev_y / tau**2 - 9.0 * self.ay / tau
        a_x, a_y = self.ax, self.ay
        self.ax += jx * dt
        self.ay += jy * dt
        c = self.compensation
        bx = M_HAT_KG * self.ax + B_HAT_NS_M * ev_x - c * self.px
        by = M_HAT_KG * self.ay + B_HAT_NS_M * ev_y - c * self.py
        fx, fy = bx, by
        if moving:
            k = p.stiffness * p.move_fraction
            fx += k * (ex_x - x) + p.damping * (ev_x - vx)
            fy += k * (ex_y - y) + p.damping * (ev_y - vy)
        else:
            fx += p.stiffness * (gx - x) - p.damping * vx
            fy += p.stiffness * (gy - y) - p.damping * vy
        self._keep(
            moving,
            (bx, by),
            (ex_x - x, ex_y - y),
            (ev_x - vx, ev_y - vy),
            (gx, gy),
            (x, y),
            (vx, vy),
            (a_x, a_y),
        )
        f = math.hypot(fx, fy)
        rate = 1.0
        if moving and f > self.comfort:  # effort against time: the plan slows down
            rate = self.comfort / f
        if f > p.force_max_n:
            fx, fy = fx * p.force_max_n / f, fy * p.force_max_n / f
        if moving:
            self.t_left -= rate * dt
        return fx, fy

    def _movement(self, gx: float, gy: float, x: float, y: float) -> None:
        """Plan a movement from (x, y) to the aim point (gx, gy)."""
        dist = math.hypot(gx - x, gy - y)
        dur = max(MIN_MOVE_S, dist / self.params.speed_m_s)
        self.gx, self.gy, self.t_left = gx, gy, dur
        # the peak force of this minimum-jerk movement with the passive robot (the baseline):
        # peak acceleration 5.77 D / T^2 and peak speed 1.875 D / T
        self.comfort = max(1.0, M_HAT_KG * 5.77 * dist / dur**2 + B_HAT_NS_M * 1.875 * dist / dur)

    def _adopt(self, target: int, t_ns: int, x: float, y: float) -> None:
        self.target = target
        if target < 0:
            self.t_left = 0.0
            return
        self.ox, self.oy = x, y
        tx, ty = self.xy[target]
        sx, sy, svx, svy = self.seen_state
        d = self.params.delay_s
        fx, fy = sx + svx * d, sy + svy * d  # where the box is expected now
        gx, gy = self._aim(target, t_ns, tx, ty, math.hypot(tx - fx, ty - fy))
        self._movement(gx, gy, fx, fy)
        self.corrected, self.correct_at = False, None

    def _aim(self, target: int, t_ns: int, tx: float, ty: float, dist: float) -> tuple[float, float]:
        """Where a movement to the target at (tx, ty), ``dist`` m away, aims (m): the target missed by
        the primary movement's endpoint error (Meyer et al. 1988), drawn per movement."""
        e = self.params.aim_error * dist
        ux, uy = self.rng.standard_normal(2).tolist()
        return tx + e * ux, ty + e * uy
