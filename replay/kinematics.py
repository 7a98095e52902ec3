"""Forward and inverse kinematics of the robot arms the studies use (Panda, UR5, Kinova Jaco 2).

Models are the URDFs that ``example-robot-data`` ships, loaded by pinocchio as kinematic
trees only (no meshes). A configuration ``q`` is one angle per arm joint (rad), in the
order of ``RobotModel.joint_names``; poses are ``(x, y, z, qx, qy, qz, qw)`` (m, unit
quaternion, scalar last, the package's ``POSE_COLUMNS``) of the end-effector frame
expressed in the robot's base frame.
"""

from __future__ import annotations

import functools
import importlib.metadata
import site
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from replay.log import POSE_COLUMNS, POSE_UNITS, Stream


@dataclass(frozen=True)
class RobotSpec:
    """Where a robot's URDF lives (relative to the robots folder) and which frames we report."""

    urdf: str
    base_frame: str
    ee_frame: str
    #: joints to lock (at 0) so that q covers the arm only
    locked: tuple[str, ...]
    #: home configuration (rad), inside the limits and away from singularities
    q_neutral: tuple[float, ...]


ROBOTS: dict[str, RobotSpec] = {
    # TCP between the fingertips (0.1034 m past the hand flange, -pi/4 about z from link8):
    # the frame franka's O_T_EE reports with the Franka Hand, so logged poses compare directly.
    "panda": RobotSpec(
        "panda_description/urdf/panda.urdf",
        "panda_link0",
        "panda_hand_tcp",
        ("panda_finger_joint1", "panda_finger_joint2"),
        (0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4),  # franka's "ready" pose
    ),
    # "base" and "tool0" are the frames the UR controller reports its TCP pose in (base_link is
    # "base" turned by pi about z), and they coincide with the standard UR DH base and end frames.
    "ur5": RobotSpec(
        "ur_description/urdf/ur5_robot.urdf",
        "base",
        "tool0",
        (),
        (0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0),
    ),
    # j2s6s200: 6-dof arm, 2 fingers that the URDF already fixes; link_base is the frame the
    # Kinova driver reports tool poses in ("base" is the mounting block, turned by pi/2 about z).
    "kinova": RobotSpec(
        "kinova_description/robots/kinova.urdf",
        "j2s6s200_link_base",
        "j2s6s200_end_effector",
        (),
        # Kinova's home position (275, 167.5, 57.5, 240, 82.5, 75 deg), continuous joints wrapped
        tuple(np.deg2rad([275.0 - 360.0, 167.5, 57.5, 240.0 - 360.0, 82.5, 75.0])),
    ),
}


def robots_dir() -> Path:
    """The ``robots`` folder of the installed example-robot-data."""
    tail = Path("share", "example-robot-data", "robots")
    candidates: list[Path] = []
    try:
        # the cmeel wheel has no python module, but its files list says where the URDFs went
        dist = importlib.metadata.distribution("example-robot-data")
        for f in dist.files or ():
            parts = Path(f).parts
            if "robots" in parts and "example-robot-data" in parts:
                i = parts.index("robots")
                candidates.append(Path(dist.locate_file(Path(*parts[: i + 1]))))
                break
    except importlib.metadata.PackageNotFoundError:
        pass
    # cmeel wheels install under site-packages/cmeel.prefix; conda/apt under <prefix>/share
    for sp in [*site.getsitepackages(), site.getusersitepackages()]:
        candidates.append(Path(sp, "cmeel.prefix") / tail)
    candidates += [Path(sys.prefix) / tail, Path("/opt/openrobots") / tail]
    for c in candidates:
        if c.is_dir():
            return c
    raise FileNotFoundError(
        "example-robot-data robots folder not found; searched: " + ", ".join(map(str, candidates))
    )


@dataclass(frozen=True)
class IkResult:
    """An IK solution: ``q`` (rad), whether ``error`` (norm of the final pose error) is under tol."""

    q: np.ndarray
    success: bool
    iterations: int
    error: float


@dataclass(frozen=True, eq=False)
class RobotModel:
    """A robot arm's kinematics: build it with ``load_robot``.

    ``joint_names`` are the arm's joints in q order; ``lower``/``upper``/``q_neutral`` are
    rad. Continuous joints get limits [-pi, pi], the range IK returns them in (FK takes any
    angle). ``base_frame`` and ``ee_frame`` are frames of the URDF. Not thread-safe: each
    model keeps one pinocchio ``Data`` as scratch space.
    """

    name: str
    model: pin.Model = field(repr=False)
    base_frame: str
    ee_frame: str
    q_neutral: np.ndarray
    joint_names: tuple[str, ...] = field(init=False)
    lower: np.ndarray = field(init=False)
    upper: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        m = self.model
        joints = list(m.joints)[1:]  # 0 is the universe
        cont = np.array([j.nq == 2 for j in joints])  # continuous joints are stored as (cos, sin)
        idx_q = np.array([j.idx_q for j in joints])
        lower = np.where(cont, -np.pi, m.lowerPositionLimit[idx_q])
        upper = np.where(cont, np.pi, m.upperPositionLimit[idx_q])
        base = m.frames[m.getFrameId(self.base_frame)]
        if base.parentJoint != 0:  # a base that moved with q would make poses in it meaningless
            raise ValueError(f"robot {self.name!r}: base frame {self.base_frame!r} is not fixed to the world")
        q_neutral = np.array(self.q_neutral, dtype=np.float64)
        if q_neutral.shape != lower.shape or np.any((q_neutral < lower) | (q_neutral > upper)):
            raise ValueError(f"robot {self.name!r}: q_neutral outside the joint limits")
        for a in (lower, upper, q_neutral):
            a.setflags(write=False)
        set_ = functools.partial(object.__setattr__, self)
        set_("joint_names", tuple(m.names[1:]))
        set_("lower", lower)
        set_("upper", upper)
        set_("q_neutral", q_neutral)
        set_("_cont", cont)
        set_("_rev_q", idx_q[~cont])
        set_("_cos_q", idx_q[cont])
        set_("_data", m.createData())
        set_("_ee_id", m.getFrameId(self.ee_frame))
        set_("_base_inv", base.placement.inverse())  # world -> base frame, fixed

    def _config(self, q: np.ndarray) -> np.ndarray:
        """Joint angles -> pinocchio configuration vector."""
        q = np.asarray(q, dtype=np.float64)
        if q.shape != self.lower.shape:
            raise ValueError(
                f"{self.name}: expected {len(self.joint_names)} joint angles, got shape {q.shape}"
            )
        cfg = np.empty(self.model.nq)
        cfg[self._rev_q] = q[~self._cont]
        cfg[self._cos_q] = np.cos(q[self._cont])
        cfg[self._cos_q + 1] = np.sin(q[self._cont])
        return cfg

    def _ee(self, cfg: np.ndarray) -> pin.SE3:
        """World pose of the end effector at a pinocchio configuration."""
        pin.forwardKinematics(self.model, self._data, cfg)
        return pin.updateFramePlacement(self.model, self._data, self._ee_id)

    def fk_matrix(self, q: np.ndarray) -> np.ndarray:
        """4x4 transform of the end-effector frame in the base frame (m)."""
        return (self._base_inv * self._ee(self._config(q))).homogeneous

    def fk(self, q: np.ndarray) -> np.ndarray:
        """End-effector pose ``(x, y, z, qx, qy, qz, qw)`` in the base frame (m, unit quaternion).

        ``q`` is (n_joints,) rad, or (N, n_joints) for (N, 7). The quaternion is taken with
        ``qw >= 0`` so that one rotation always gives the same numbers.
        """
        q = np.asarray(q, dtype=np.float64)
        if q.ndim == 2:
            return np.array([self.fk(row) for row in q]).reshape(-1, 7)
        m = self._base_inv * self._ee(self._config(q))
        quat = pin.Quaternion(m.rotation).coeffs()  # (x, y, z, w)
        quat = quat / np.linalg.norm(quat) * (1.0 if quat[3] >= 0 else -1.0)
        return np.concatenate([m.translation, quat])

    def _clamp(self, q: np.ndarray) -> np.ndarray:
        # continuous joints have no stops, so they are wrapped into [-pi, pi) rather than clipped
        q = np.where(self._cont, (q + np.pi) % (2 * np.pi) - np.pi, q)
        return np.clip(q, self.lower, self.upper)

    def _seed(self, k: int) -> np.ndarray:
        """The k-th restart: a fixed low-discrepancy (Kronecker) sequence over the joint box."""
        n = len(self.joint_names)
        g = 2.0
        for _ in range(30):  # g ** (n + 1) = g + 1, the generalised golden ratio
            g = (1.0 + g) ** (1.0 / (n + 1))
        return self.lower + ((0.5 + k * g ** -np.arange(1.0, n + 1)) % 1.0) * (self.upper - self.lower)

    def _solve(self, error_and_jacobian, q0, max_iter: int, tol: float, damping: float, restarts: int):
        # Damped least squares, dq = J^T (J J^T + lambda I)^-1 e, lambda = damping * min(1, |e|):
        # damped far from the target, nearly Gauss-Newton close to it, so that targets near a
        # singularity still converge fast. The step is capped so that a far target cannot throw
        # the arm across its range at once. The joints are 1-dof revolute, for which
        # pinocchio.integrate is plain addition of angles; adding in angle space lets us clamp
        # to the limits, which the (cos, sin) form of continuous joints can't. A single start
        # ends in a local minimum (joint stops, wrong elbow/wrist branch, stretched elbow) for
        # 5-20 % of random targets, so stalled attempts restart from fixed seeds.
        total, closest = 0, None
        for k in range(restarts + 1):
            start = (self.q_neutral if q0 is None else q0) if k == 0 else self._seed(k)
            q = self._clamp(np.array(start, dtype=np.float64))
            best, since = np.inf, 0
            for it in range(max_iter + 1):
                e, jac = error_and_jacobian(q)
                err = float(np.linalg.norm(e))
                if err < tol:
                    return IkResult(q, True, total + it, err)
                if err < 0.9 * best:
                    best, since = err, 0
                else:
                    since += 1
                if it == max_iter or since >= 20:  # 20 steps without a 10 % gain: stuck
                    break
                dq = jac.T @ np.linalg.solve(jac @ jac.T + damping * min(1.0, err) * np.eye(len(e)), e)
                dq *= min(1.0, 0.5 / max(float(np.abs(dq).max()), 1e-12))  # at most 0.5 rad a joint
                q = self._clamp(q + dq)
            total += it
            if closest is None or err < closest[1]:
                closest = (q, err)
        # out of reach: the closest approach (say, the arm stretched toward an object) is most useful
        return IkResult(closest[0], False, total, closest[1])

    def ik(
        self,
        target_pose7: np.ndarray,
        q0: np.ndarray | None = None,
        max_iter: int = 200,
        tol: float = 1e-6,
        damping: float = 1e-3,
        restarts: int = 8,
    ) -> IkResult:
        """Joint angles (rad) that put the end effector at a pose ``(x, y, z, qx, qy, qz, qw)``.

        The target is in the base frame (m, quaternion scalar last). The error is the 6-D
        ``log6`` of the end-effector-to-target transform (m and rad, end-effector frame);
        ``success`` means its norm fell below ``tol``. Starts from ``q0`` (default
        ``q_neutral``), then if that stalls from up to ``restarts`` fixed seeds, each for at
        most ``max_iter`` steps. Deterministic; never raises for an unreachable target (it
        then returns the closest approach with ``success=False``).
        """
        t = np.asarray(target_pose7, dtype=np.float64)
        quat = pin.Quaternion(t[6], t[3], t[4], t[5]).normalized()  # pinocchio's order is (w, x, y, z)
        o_m_target = self._base_inv.inverse() * pin.SE3(quat.matrix(), t[:3])

        def error_and_jacobian(q):
            cfg = self._config(q)
            ee_m_target = self._ee(cfg).actInv(o_m_target)
            e = pin.log6(ee_m_target).vector
            # the LOCAL Jacobian gives the end-effector twist; Jlog6 maps that twist to de/dt
            jac = pin.computeFrameJacobian(self.model, self._data, cfg, self._ee_id, pin.LOCAL)
            return e, pin.Jlog6(ee_m_target.inverse()) @ jac

        return self._solve(error_and_jacobian, q0, max_iter, tol, damping, restarts)

    def ik_position(
        self,
        target_xyz: np.ndarray,
        q0: np.ndarray | None = None,
        max_iter: int = 200,
        tol: float = 1e-6,
        damping: float = 1e-3,
        restarts: int = 8,
    ) -> IkResult:
        """Joint angles (rad) that put the end-effector origin at ``target_xyz`` (m, base frame).

        Orientation is free; ``error`` is the position error (m). Otherwise as ``ik``.
        """
        target = self._base_inv.inverse().act(np.asarray(target_xyz, dtype=np.float64))

        def error_and_jacobian(q):
            cfg = self._config(q)
            e = target - self._ee(cfg).translation
            # LOCAL_WORLD_ALIGNED: the linear rows are the origin's velocity in world axes, like e
            jac = pin.computeFrameJacobian(self.model, self._data, cfg, self._ee_id, pin.LOCAL_WORLD_ALIGNED)
            return e, jac[:3]

        return self._solve(error_and_jacobian, q0, max_iter, tol, damping, restarts)


@functools.cache
def load_robot(name: str) -> RobotModel:
    """The kinematic model of a robot of ``ROBOTS`` (``"panda"``, ``"ur5"``, ``"kinova"``), cached."""
    if name not in ROBOTS:
        raise KeyError(f"unknown robot {name!r}; known robots: {', '.join(sorted(ROBOTS))}")
    spec = ROBOTS[name]
    urdf = robots_dir() / spec.urdf
    if not urdf.is_file():
        raise FileNotFoundError(f"URDF of robot {name!r} not found at {urdf}")
    model = pin.buildModelFromUrdf(str(urdf))  # kinematics only: no meshes are read
    if spec.locked:
        # lock the fingers (at 0, closed) so that q has exactly the arm's joints
        model = pin.buildReducedModel(model, [model.getJointId(j) for j in spec.locked], pin.neutral(model))
    for f in (spec.base_frame, spec.ee_frame):
        if not model.existFrame(f):
            raise ValueError(f"robot {name!r}: frame {f!r} not in {urdf}")
    return RobotModel(name, model, spec.base_frame, spec.ee_frame, np.array(spec.q_neutral))


def fk_stream(robot: RobotModel, joints: Stream) -> Stream:
    """``robot/ee_pose`` (base frame, POSE_COLUMNS) from a joint-angle stream (rad, columns = joint names).

    Columns are matched to the robot's joints by name; extra columns are ignored. Rows with a
    non-finite angle give NaN poses, so gaps in the log stay gaps.
    """
    missing = [j for j in robot.joint_names if j not in joints.columns]
    if missing:
        raise KeyError(f"stream {joints.name!r} lacks joint(s) {', '.join(missing)} of robot {robot.name!r}")
    idx = [joints.columns.index(j) for j in robot.joint_names]
    bad = {joints.units[i] for i in idx} - {"rad", ""}
    if bad:
        raise ValueError(f"stream {joints.name!r}: joint angles must be in rad, not {', '.join(sorted(bad))}")
    q = joints.values[:, idx]
    poses = np.full((len(joints), 7), np.nan)
    ok = np.isfinite(q).all(axis=1)
    if ok.any():
        poses[ok] = robot.fk(q[ok])
    return Stream("robot/ee_pose", joints.t_ns, poses, POSE_COLUMNS, POSE_UNITS, robot.base_frame)
