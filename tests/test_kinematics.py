"""Kinematics: FK against independent DH and URDF-chain models, IK round trips, fk_stream."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from replay.kinematics import ROBOTS, RobotSpec, fk_stream, load_robot, robots_dir
from replay.log import POSE_COLUMNS, POSE_UNITS, Stream

NAMES = sorted(ROBOTS)


# --- independent reference models ------------------------------------------------------------


def _rz(t: float) -> np.ndarray:
    T = np.eye(4)
    T[:2, :2] = [[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]]
    return T


def _rx(t: float) -> np.ndarray:
    T = np.eye(4)
    T[1:3, 1:3] = [[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]]
    return T


def _tr(x: float, y: float, z: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = [x, y, z]
    return T


def ur5_dh(q: np.ndarray) -> np.ndarray:
    """Standard (distal) DH of the UR5, from Universal Robots' published parameters.

    Its base frame is the controller's "base" (ROS base_link turned by pi about z) and its
    last frame is the flange, which in the URDF is tool0 with no further offset: that is why
    the module reports UR poses base -> tool0, and why the whole 4x4 can be compared.
    """
    d = [0.089159, 0, 0, 0.10915, 0.09465, 0.0823]
    a = [0, -0.425, -0.39225, 0, 0, 0]
    alpha = [np.pi / 2, 0, 0, np.pi / 2, -np.pi / 2, 0]
    T = np.eye(4)
    for i in range(6):
        T = T @ _rz(q[i]) @ _tr(0, 0, d[i]) @ _tr(a[i], 0, 0) @ _rx(alpha[i])
    return T


def panda_dh(q: np.ndarray) -> np.ndarray:
    """Franka's published modified (Craig) DH, then flange, hand and TCP.

    Flange: 0.107 m along z of frame 7; the hand is turned -pi/4 about z; the TCP (franka's
    default EE frame, panda_hand_tcp in the URDF) is 0.1034 m further along z.
    """
    a = [0, 0, 0, 0.0825, -0.0825, 0, 0.088]
    d = [0.333, 0, 0.316, 0, 0.384, 0, 0]
    alpha = [0, -np.pi / 2, np.pi / 2, np.pi / 2, -np.pi / 2, np.pi / 2, np.pi / 2]
    T = np.eye(4)
    for i in range(7):
        T = T @ _rx(alpha[i]) @ _tr(a[i], 0, 0) @ _rz(q[i]) @ _tr(0, 0, d[i])
    return T @ _tr(0, 0, 0.107) @ _rz(-np.pi / 4) @ _tr(0, 0, 0.1034)


def urdf_chain(robot, q: np.ndarray) -> np.ndarray:
    """base -> EE transform by composing the URDF's joint origins and axes by hand (no pinocchio)."""
    root = ET.parse(robots_dir() / ROBOTS[robot.name].urdf).getroot()
    by_child = {j.find("child").get("link"): j for j in root.findall("joint")}  # not transmissions
    angles = dict(zip(robot.joint_names, q, strict=True))

    def from_root(link: str) -> np.ndarray:
        T = np.eye(4)
        while link in by_child:  # walk up to the root link, composing on the left
            joint = by_child[link]
            origin = joint.find("origin")
            step = np.eye(4)
            rpy = [float(v) for v in origin.get("rpy", "0 0 0").split()]
            step[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()  # URDF rpy: fixed axes x, y, z
            step[:3, 3] = [float(v) for v in origin.get("xyz", "0 0 0").split()]
            if joint.get("type") in ("revolute", "continuous"):
                axis = np.array([float(v) for v in joint.find("axis").get("xyz").split()])
                step[:3, :3] = (
                    step[:3, :3] @ Rotation.from_rotvec(axis * angles[joint.get("name")]).as_matrix()
                )
            T = step @ T
            link = joint.find("parent").get("link")
        return T

    # the UR5's "base" hangs off base_link beside the arm, so go through the root for both
    return np.linalg.inv(from_root(robot.base_frame)) @ from_root(robot.ee_frame)


def random_q(robot, n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(robot.lower, robot.upper, size=(n, len(robot.joint_names)))


def rotation_error(a7: np.ndarray, b7: np.ndarray) -> float:
    """Angle (rad) between the rotations of two poses."""
    return float((Rotation.from_quat(a7[3:]).inv() * Rotation.from_quat(b7[3:])).magnitude())


# --- models --------------------------------------------------------------------------------


def test_models_have_the_arm_joints_only():
    panda = load_robot("panda")
    assert panda.joint_names == tuple(f"panda_joint{i}" for i in range(1, 8))  # no finger joints
    assert len(load_robot("ur5").joint_names) == 6
    assert load_robot("kinova").joint_names == tuple(f"j2s6s200_joint_{i}" for i in range(1, 7))
    for name in NAMES:
        r = load_robot(name)
        assert r.lower.shape == r.upper.shape == r.q_neutral.shape == (len(r.joint_names),)
        assert np.all(r.lower < r.upper)
        assert np.all((r.lower <= r.q_neutral) & (r.q_neutral <= r.upper))
    assert load_robot("ur5") is load_robot("ur5")  # cached


def test_unknown_robot_and_missing_urdf(monkeypatch):
    with pytest.raises(KeyError, match="kinova.*panda.*ur5"):
        load_robot("abb")
    monkeypatch.setitem(ROBOTS, "ghost", RobotSpec("ghost_description/ghost.urdf", "b", "e", (), (0.0,)))
    with pytest.raises(FileNotFoundError, match=r"'ghost'.*ghost_description/ghost\.urdf"):
        load_robot("ghost")


# --- forward kinematics --------------------------------------------------------------------


def test_ur5_fk_matches_dh():
    r = load_robot("ur5")
    zero = r.fk_matrix(np.zeros(6))
    # stretched arm: x = a2 + a3, y = -(d4 + d6), z = d1 - d5
    np.testing.assert_allclose(zero[:3, 3], [-0.81725, -0.19145, 0.089159 - 0.09465], atol=1e-9)
    for q in [np.zeros(6), r.q_neutral, np.full(6, 0.3), *random_q(r, 5, seed=1)]:
        np.testing.assert_allclose(r.fk_matrix(q), ur5_dh(q), atol=1e-9)


def test_panda_fk_matches_dh():
    r = load_robot("panda")
    # all zeros is outside joint 4's range, but FK is still defined there: link8 at z = 0.926
    np.testing.assert_allclose(r.fk(np.zeros(7))[:3], [0.088, 0, 0.926 - 0.1034], atol=1e-9)
    for q in [np.zeros(7), r.q_neutral, *random_q(r, 5, seed=2)]:
        np.testing.assert_allclose(r.fk_matrix(q), panda_dh(q), atol=1e-9)


@pytest.mark.parametrize("name", NAMES)
def test_fk_matches_urdf_chain(name):
    # catches a wrong joint order, a wrong EE/base frame or a bad (cos, sin) encoding of the
    # Kinova's continuous joints, with angles past pi to exercise the wrap
    r = load_robot(name)
    qs = [r.q_neutral, *random_q(r, 4, seed=3), r.q_neutral + 2.5]
    for q in qs:
        np.testing.assert_allclose(r.fk_matrix(q), urdf_chain(r, q), atol=1e-9)


def test_kinova_reach_and_base_rotation():
    r = load_robot("kinova")
    p = r.fk(r.q_neutral)[:3]
    assert 0.2 < np.linalg.norm(p) < 0.9  # Jaco 2 reach is 0.90 m; home is tucked in front
    for theta in (0.3, -1.0, 2.0):
        q = r.q_neutral.copy()
        q[0] += theta
        moved = r.fk(q)[:3]
        # joint 1's axis points down (URDF origin rpy = (0, pi, 0)), so +theta turns the arm by
        # -theta about the base's z axis; height and distance from the axis are unchanged
        np.testing.assert_allclose(moved, Rotation.from_euler("z", -theta).apply(p), atol=1e-12)


@pytest.mark.parametrize("name", NAMES)
def test_fk_pose_layout_and_quaternion(name):
    r = load_robot(name)
    qs = random_q(r, 6, seed=4)
    poses = r.fk(qs)
    assert poses.shape == (6, 7)
    for q, pose in zip(qs, poses, strict=True):
        np.testing.assert_array_equal(pose, r.fk(q))  # batch = one at a time
        T = r.fk_matrix(q)
        np.testing.assert_allclose(pose[:3], T[:3, 3], atol=1e-15)
        assert abs(np.linalg.norm(pose[3:]) - 1.0) < 1e-12
        assert pose[6] >= 0
        ref = Rotation.from_matrix(T[:3, :3]).as_quat()  # scipy: scalar last
        ref *= np.sign(ref[3]) or 1.0
        np.testing.assert_allclose(pose[3:], ref, atol=1e-9)


def test_fk_rejects_wrong_length():
    with pytest.raises(ValueError, match="7 joint angles"):
        load_robot("panda").fk(np.zeros(9))


# --- inverse kinematics --------------------------------------------------------------------


@pytest.mark.parametrize("name", NAMES)
def test_ik_round_trip(name):
    r = load_robot(name)
    qs = random_q(r, 60, seed=5)
    results = [r.ik(r.fk(q)) for q in qs]
    rate = np.mean([res.success for res in results])
    assert rate >= 0.9, f"{name}: IK success rate {rate:.0%}"
    for q, res in zip(qs, results, strict=True):
        assert np.all((r.lower <= res.q) & (res.q <= r.upper))
        if res.success:
            target, reached = r.fk(q), r.fk(res.q)
            assert np.linalg.norm(reached[:3] - target[:3]) < 1e-5
            assert rotation_error(reached, target) < 1e-4
            assert res.error < 1e-6


@pytest.mark.parametrize("name", NAMES)
def test_ik_position_round_trip(name):
    r = load_robot(name)
    qs = random_q(r, 30, seed=6)
    results = [r.ik_position(r.fk(q)[:3]) for q in qs]
    assert np.mean([res.success for res in results]) >= 0.9
    for q, res in zip(qs, results, strict=True):
        assert np.all((r.lower <= res.q) & (res.q <= r.upper))
        if res.success:
            assert np.linalg.norm(r.fk(res.q)[:3] - r.fk(q)[:3]) < 1e-5


def test_ik_is_deterministic_and_starts_from_q0():
    r = load_robot("panda")
    target = r.fk(random_q(r, 1, seed=7)[0])
    a, b = r.ik(target), r.ik(target)
    np.testing.assert_array_equal(a.q, b.q)
    assert a.iterations == b.iterations
    q_true = random_q(r, 1, seed=8)[0]
    at = r.ik(r.fk(q_true), q0=q_true)
    assert at.success and at.iterations == 0
    np.testing.assert_array_equal(at.q, q_true)


@pytest.mark.parametrize("name", NAMES)
def test_ik_unreachable_target_fails_quietly(name):
    r = load_robot(name)
    far = np.array([5.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
    res = r.ik(far, max_iter=50, restarts=2)
    assert not res.success and res.error > 3.0
    assert np.all((r.lower <= res.q) & (res.q <= r.upper))
    res = r.ik_position(far[:3], max_iter=50, restarts=2)
    assert not res.success and res.error > 3.0  # 5 m is well past every arm's reach
    # the closest approach is returned: the arm reaches out toward +x
    reached = r.fk(res.q)[:3]
    assert reached[0] > 0.5 and np.isclose(res.error, np.linalg.norm(far[:3] - reached))


# --- fk_stream -----------------------------------------------------------------------------


def test_fk_stream_matches_columns_by_name():
    r = load_robot("kinova")
    qs = random_q(r, 5, seed=9)
    qs[2, 3] = np.nan  # a gap in the log stays a gap
    t = np.arange(5, dtype=np.int64) * 10_000_000
    cols = (*r.joint_names, "j2s6s200_joint_finger_1")
    values = np.column_stack([qs, np.full(5, 0.7)])
    ordered = fk_stream(r, Stream("robot/joints", t, values, cols, ("rad",) * 7))
    perm = np.random.default_rng(10).permutation(len(cols))
    shuffled = Stream("robot/joints", t, values[:, perm], tuple(cols[i] for i in perm), ("rad",) * 7)
    out = fk_stream(r, shuffled)
    assert out == ordered
    assert out.name == "robot/ee_pose" and out.frame == r.base_frame == "j2s6s200_link_base"
    assert out.columns == POSE_COLUMNS and out.units == POSE_UNITS
    np.testing.assert_array_equal(out.t_ns, t)
    assert np.isnan(out.values[2]).all()
    keep = [0, 1, 3, 4]
    np.testing.assert_array_equal(out.values[keep], r.fk(qs[keep]))


def test_fk_stream_names_a_missing_joint():
    r = load_robot("ur5")
    cols = tuple(j for j in r.joint_names if j != "elbow_joint")
    joints = Stream("robot/joints", np.arange(3), np.zeros((3, 5)), cols)
    with pytest.raises(KeyError, match="elbow_joint"):
        fk_stream(r, joints)
    in_deg = Stream("robot/joints", np.arange(3), np.zeros((3, 6)), r.joint_names, ("deg",) * 6)
    with pytest.raises(ValueError, match="rad, not deg"):
        fk_stream(r, in_deg)
