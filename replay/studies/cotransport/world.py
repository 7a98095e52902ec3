"""The co-transport world (issue #8): a rigid tray carried by a robot and a person.

World frame: origin at the table centre, x from the robot toward the person, y to the robot's
left, z up (m, s, N, N·m). The tray (1.0 m long, 2 kg) is held by the robot's gripper at one
end, the grasp point, and by the person at the other, ``GRIP_M`` along the tray's +x axis.
The grasp point is what the robot controls and what ``robot/ee_pose`` and ``robot/state``
report; the person's targets are targets of the grasp point. The tray stays level at
``Z_HOLD_M`` above the table and turns about z only (heading ``yaw``, rad).

Robot (``step``, physics at ``PHYSICS_HZ``, semi-implicit Euler). In x and y a virtual mass
``M_KG`` (the tray's 2 kg included) and damping: with ``Command.target`` NaN, pure admittance
``M a + B_ADM v = F`` (the demonstrator: 10 N gives 0.4 m/s, a time constant of 0.2 s, light
enough that a person moves it comfortably, damped enough to be still when let go); with a
finite target, impedance ``M a + B_IMP v + K_IMP (x - x_ref) = F``, so a poor reference still
yields to the person but costs force (0.1 m off costs 30 N) and time. z is a stiff spring to
``Z_HOLD_M``. Heading: ``I_YAW w' + B_YAW w = tau_w``, where ``tau_w`` is the person's wrist
torque: the robot subtracts the lever-arm moment of the person's force from the measured
torque (it knows the tray's length), so a sideways push translates the tray instead of swinging
it about the gripper. The dynamics use the true wrench; sensor noise is a measurement effect.

Sensing. ``robot/wrench`` is what the robot's wrist F/T sensor, between the gripper and the
tray, measures: the wrench the tray exerts on the gripper, i.e. the person's wrench carried
through the tray minus the tray's own inertia (``F_s = F_h - m_tray a``; torques about the grasp
point, ``tau_s = r x F_h + tau_w - r_c x m_tray a - I_tray alpha`` with the tray's centre
``r_c`` half-way along it), the tray's weight tared out, plus a per-trial offset (a tare is
never exact; ``SENSOR_OFFSET_N``, ``SENSOR_OFFSET_NM``, drawn at reset) and white noise
(``FORCE_NOISE_N``, ``TORQUE_NOISE_NM``). It is the only force a policy reads, in training
and in test. ``human/wrench`` is the person's own wrench on the tray (world frame, torques
about the grasp point, ``tau = r x F + tau_w`` with ``r = GRIP_M (cos yaw, sin yaw, 0)``),
with the same white noise: the evaluation's ground truth (human force, the collaborative
ratio), as a handle sensor would give it, and never a policy input. A sample is stamped at the
end of the millisecond whose force it reads, so the sample at a tick reads the force that led to
the pose there. ``WorldState`` is a value (a NamedTuple): copy it to branch a run.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from replay.log import EPOCH_NS, POSE_COLUMNS, POSE_UNITS, WRENCH_COLUMNS, WRENCH_UNITS, Event
from replay.pipelines.base import Command, Context, Observation

from .human import HumanAction, TrialPlan

CONTROL_HZ = 50.0  # the engine's tick and the person's decisions
PHYSICS_HZ = 1000.0
PHYSICS_DT_NS = 1_000_000
STATE_HZ = 100.0
CAMERA_HZ = 15.0
MAX_S = 20.0  # s: a trial's time limit (the world ends the trial there)
GRIP_M = 1.0  # the person's grip along the tray's +x axis from the grasp point
TRAY_KG = 2.0
Z_HOLD_M = 0.25  # the tray's height above the table (m)
M_KG = 5.0  # the robot's virtual mass in x, y, z (kg, the tray's mass included)
B_ADM = 25.0  # N·s/m, admittance damping (target NaN)
K_IMP, B_IMP = 300.0, 40.0  # N/m and N·s/m: impedance around a finite target
K_Z, B_Z = 10000.0, 450.0  # N/m and N·s/m: the height spring (about critically damped)
I_YAW, B_YAW = 0.5, 3.0  # kg·m² and N·m·s/rad: the heading's admittance
FORCE_NOISE_N = 0.15  # F/T sensor noise std (N); assumed, of the order of a 6-axis sensor's resolution
TORQUE_NOISE_NM = 0.01  # (N·m)
SENSOR_OFFSET_N = 0.5  # N: the wrist sensor's residual offset after taring, uniform +-, per trial (assumed)
SENSOR_OFFSET_NM = 0.05  # N·m: the same for its torques (assumed)
I_TRAY = TRAY_KG * GRIP_M**2 / 3.0  # kg·m²: a uniform 1 m bar about its end
#: s: the person's commanded planar force reaches the hand through muscle activation, a first-order
#: lag (activation time constants of tens of ms, Zajac 1989): a re-plan changes the force smoothly
TAU_MUSCLE_S = 0.04
_N = 16  # normal draws per millisecond: 4 tremor, 6 + 6 sensor noise
_BLOCK = 4096  # rows of normal draws fetched at a time

STATE_COLUMNS = ("x", "y", "z", "r11", "r21", "r31", "r12", "r22", "r32")
STATE_UNITS = ("m", "m", "m") + ("1",) * 6
COLUMNS = {
    "human/wrench": (WRENCH_COLUMNS, WRENCH_UNITS, "world"),
    "robot/wrench": (WRENCH_COLUMNS, WRENCH_UNITS, "world"),
    "robot/ee_pose": (POSE_COLUMNS, POSE_UNITS, "world"),
    "robot/state": (STATE_COLUMNS, STATE_UNITS, "world"),
    "truth/human_target": (("x", "y", "z"), ("m", "m", "m"), "world"),
    "truth/target_index": (("index",), ("index",), ""),
}


class WorldState(NamedTuple):
    """A copyable value: time, the grasp point's pose and velocity, the person's tremor, the
    latest sensor sample, the person's current target, the events so far, whether it ended."""

    t_ns: int
    x: float  # the grasp point (m) and heading (rad)
    y: float
    z: float
    yaw: float
    vx: float  # its velocity (m/s, rad/s)
    vy: float
    vz: float
    wz: float
    tremor: tuple[float, float, float, float]  # the person's AR(1) tremor: fx fy fz (N), tz (N·m)
    drive: tuple[float, float]  # the person's planar force after muscle activation (N)
    wrench: tuple[float, ...]  # the person's wrench, latest sample (stamped t_ns)
    ft: tuple[float, ...]  # the wrist F/T sensor's latest sample (stamped t_ns)
    index: int  # the person's current target
    tx: float
    ty: float
    events: tuple[Event, ...]
    finished: bool


def pose_row(x: float, y: float, z: float, yaw: float) -> list[float]:
    """``POSE_COLUMNS`` of the grasp point: position and the quaternion of a heading ``yaw``."""
    return [x, y, z, 0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw)]


def state_row(x: float, y: float, z: float, yaw: float) -> list[float]:
    """``STATE_COLUMNS``: position and the first two columns of R(world <- ee) = Rz(yaw)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return [x, y, z, c, s, 0.0, -s, c, 0.0]


class CotransportWorld:
    """The tray, the robot's admittance or impedance, the F/T sensor (the ``World`` protocol)."""

    columns = COLUMNS

    def __init__(
        self,
        plan: TrialPlan,
        max_s: float = MAX_S,
        offset: tuple[float, ...] | None = None,
        start_ns: int | None = None,
    ) -> None:
        """``offset``: the wrist sensor's six offsets (N, N·m) instead of drawn ones (they are
        still drawn, so the generator's sequence is the same); ``start_ns``: the trial's start on
        the log's clock (its time limit counts from there) instead of ``EPOCH_NS``. Both for a
        world continued from a recording (``handover``); None keeps a fresh trial's."""
        self.plan, self.max_ns = plan, int(round(max_s * 1e9))
        self.offset_given, self.start_ns = offset, start_ns

    def reset(self, ctx: Context) -> WorldState:
        self.rng, self._w, self._k = ctx.rng, [], 0
        self.t0 = EPOCH_NS if self.start_ns is None else int(self.start_ns)
        sx, sy, syaw = self.plan.start
        r = self.plan.reaches[0]
        first = r.decoy if r.decoy >= 0 else r.goal
        tx, ty, _ = self.plan.targets[first]
        self.offset = tuple(
            float(v)
            for v in self.rng.uniform(-1.0, 1.0, 6) * ([SENSOR_OFFSET_N] * 3 + [SENSOR_OFFSET_NM] * 3)
        )
        if self.offset_given is not None:
            self.offset = tuple(float(v) for v in self.offset_given)
        n = self._normals()
        zero = (
            n[4] * FORCE_NOISE_N, n[5] * FORCE_NOISE_N, n[6] * FORCE_NOISE_N,
            n[7] * TORQUE_NOISE_NM, n[8] * TORQUE_NOISE_NM, n[9] * TORQUE_NOISE_NM,
        )  # fmt: skip
        ft = tuple(
            o + n[10 + i] * (FORCE_NOISE_N if i < 3 else TORQUE_NOISE_NM) for i, o in enumerate(self.offset)
        )
        events = (Event(self.t0, "trial_start", {"targets": len(self.plan.targets)}),)
        return WorldState(
            self.t0, sx, sy, Z_HOLD_M, syaw, 0.0, 0.0, 0.0, 0.0, (0.0,) * 4, (0.0, 0.0), zero, ft, first,
            tx, ty, events, False,
        )  # fmt: skip

    def _normals(self) -> list[float]:
        if self._k + _N > len(self._w):
            self._w, self._k = self.rng.standard_normal(_N * _BLOCK).tolist(), 0
        k = self._k
        self._k = k + _N
        return self._w[k : k + _N]

    def observe(self, s: WorldState) -> Observation:
        row = np.array(
            [*s.wrench, *s.ft, *pose_row(s.x, s.y, s.z, s.yaw), *state_row(s.x, s.y, s.z, s.yaw),
             s.tx, s.ty, Z_HOLD_M, float(s.index)]
        )  # fmt: skip
        values = {
            "human/wrench": row[0:6],
            "robot/wrench": row[6:12],
            "robot/ee_pose": row[12:19],
            "robot/state": row[19:28],
            "truth/human_target": row[28:31],
            "truth/target_index": row[31:32],
        }
        return Observation(s.t_ns, values, dict.fromkeys(values, s.t_ns))

    def step(self, s: WorldState, command: Command, human: HumanAction, dt_ns: int) -> WorldState:
        return self.advance(s, command, human, dt_ns)

    def advance(
        self, s: WorldState, command: Command, human: HumanAction, dt_ns: int, sink: list | None = None
    ) -> WorldState:
        """``step``; with a ``sink``, one row per millisecond is appended to it: the person's
        wrench (6), the wrist sensor's (6), x y z yaw, the target index, stamped at the end of
        that millisecond."""
        if s.finished:
            return s._replace(t_ns=s.t_ns + dt_ns)
        n = max(1, int(round(dt_ns / PHYSICS_DT_NS)))
        sub_ns = dt_ns // n
        h = sub_ns * 1e-9
        tg = command.target
        rx, ry = float(tg[0]), float(tg[1])
        k_imp, b = (K_IMP, B_IMP) if math.isfinite(rx) and math.isfinite(ry) else (0.0, B_ADM)
        if k_imp == 0.0:
            rx = ry = 0.0
        p = human.params
        kh, dh, bff, fmax = p.stiffness, p.damping, p.feedforward, p.force_max_n
        a_tr = math.exp(-h / p.tremor_tau_s)
        c_tr = math.sqrt(1.0 - a_tr * a_tr)
        sn, sz, st = c_tr * p.tremor_n, 0.5 * c_tr * p.tremor_n, c_tr * p.wrist_tremor_nm
        t0, dur, cf = human.t0_ns, human.dur_s, human.coef
        x, y, z, yaw, vx, vy, vz, wz = s.x, s.y, s.z, s.yaw, s.vx, s.vy, s.vz, s.wz
        nx, ny, nz, nt = s.tremor
        mx, my = s.drive
        a_m = math.exp(-h / TAU_MUSCLE_S)
        t = s.t_ns
        idx = float(human.index)
        reading, ft = s.wrench, s.ft
        ox, oy, oz, otx, oty, otz = self.offset
        hc = 0.5 * GRIP_M  # the tray's centre along it
        for _ in range(n):
            # the desired point: the person's current plan (a quintic per axis), at rest after it
            u = min(max((t - t0) * 1e-9, 0.0), dur)
            xd = cf[0] + u * (cf[3] + u * (cf[6] + u * (cf[9] + u * (cf[12] + u * cf[15]))))
            yd = cf[1] + u * (cf[4] + u * (cf[7] + u * (cf[10] + u * (cf[13] + u * cf[16]))))
            ad = cf[2] + u * (cf[5] + u * (cf[8] + u * (cf[11] + u * (cf[14] + u * cf[17]))))
            if u < dur:
                vxd = cf[3] + u * (2 * cf[6] + u * (3 * cf[9] + u * (4 * cf[12] + u * 5 * cf[15])))
                vyd = cf[4] + u * (2 * cf[7] + u * (3 * cf[10] + u * (4 * cf[13] + u * 5 * cf[16])))
                wd = cf[5] + u * (2 * cf[8] + u * (3 * cf[11] + u * (4 * cf[14] + u * 5 * cf[17])))
            else:
                vxd = vyd = wd = 0.0
            fx = bff * vxd + kh * (xd - x) + dh * (vxd - vx)
            fy = bff * vyd + kh * (yd - y) + dh * (vyd - vy)
            f = math.hypot(fx, fy)
            if f > fmax:
                fx, fy = fx * fmax / f, fy * fmax / f
            mx, my = a_m * mx + (1.0 - a_m) * fx, a_m * my + (1.0 - a_m) * fy
            fx, fy = mx, my
            w = self._normals()
            nx, ny = a_tr * nx + sn * w[0], a_tr * ny + sn * w[1]
            nz, nt = a_tr * nz + sz * w[2], a_tr * nt + st * w[3]
            fx, fy, fz = fx + nx, fy + ny, p.lift_n + nz
            tw = p.wrist_k * (ad - yaw) + p.wrist_d * (wd - wz) + nt
            c, si = math.cos(yaw), math.sin(yaw)
            lx, ly = GRIP_M * c, GRIP_M * si
            ax = (fx - b * vx - k_imp * (x - rx)) / M_KG
            ay = (fy - b * vy - k_imp * (y - ry)) / M_KG
            az = (fz - B_Z * vz - K_Z * (z - Z_HOLD_M)) / M_KG
            alpha = (tw - B_YAW * wz) / I_YAW
            vx, vy, vz, wz = vx + h * ax, vy + h * ay, vz + h * az, wz + h * alpha
            x, y, z, yaw = x + h * vx, y + h * vy, z + h * vz, yaw + h * wz
            t += sub_ns
            tzh = lx * fy - ly * fx + tw
            reading = (
                fx + FORCE_NOISE_N * w[4], fy + FORCE_NOISE_N * w[5], fz + FORCE_NOISE_N * w[6],
                ly * fz + TORQUE_NOISE_NM * w[7], -lx * fz + TORQUE_NOISE_NM * w[8],
                tzh + TORQUE_NOISE_NM * w[9],
            )  # fmt: skip
            # the wrist sensor: the person's wrench through the tray less the tray's inertia
            gx, gy, gz = fx - TRAY_KG * ax, fy - TRAY_KG * ay, fz - TRAY_KG * az
            ft = (
                gx + ox + FORCE_NOISE_N * w[10], gy + oy + FORCE_NOISE_N * w[11],
                gz + oz + FORCE_NOISE_N * w[12],
                ly * fz - hc * si * TRAY_KG * az + otx + TORQUE_NOISE_NM * w[13],
                -lx * fz + hc * c * TRAY_KG * az + oty + TORQUE_NOISE_NM * w[14],
                tzh - hc * (c * TRAY_KG * ay - si * TRAY_KG * ax) - I_TRAY * alpha + otz
                + TORQUE_NOISE_NM * w[15],
            )  # fmt: skip
            if sink is not None:
                sink.append((*reading, *ft, x, y, z, yaw, idx))
        events = s.events + human.events
        finished = False
        if human.done:
            events, finished = events + (Event(t, "trial_end", {"reason": "done"}),), True
        elif t - self.t0 >= self.max_ns:
            events, finished = events + (Event(t, "trial_end", {"reason": "time_limit"}),), True
        return WorldState(
            t, x, y, z, yaw, vx, vy, vz, wz, (nx, ny, nz, nt), (mx, my), reading, ft, human.index, human.tx,
            human.ty, events, finished,
        )  # fmt: skip

    def done(self, state: WorldState) -> bool:
        return state.finished

    def events(self, state: WorldState) -> tuple[Event, ...]:
        return state.events
