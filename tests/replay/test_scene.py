"""The replay draws the simulator's Panda where its kinematics put it, and objects where they were."""
from __future__ import annotations

import numpy as np

from phypush_data.records import ObjectGeometry
from phypush_data.replay import scene
from phypush_data.robot.kinematics import panda_kinematics, quat_wxyz_to_matrix
from replay_pushes import READY_Q, arm_path


def _matrix(quat_xyzw: np.ndarray) -> np.ndarray:
    x, y, z, w = quat_xyzw
    return quat_wxyz_to_matrix(np.array([w, x, y, z]))


def test_link_poses_end_where_the_kinematics_put_the_end_effector():
    model = scene.panda_model()
    rng = np.random.default_rng(0)
    q = READY_Q + 0.3 * rng.standard_normal((5, 7))
    positions, quats = model.link_poses(q)
    assert positions.shape == (len(model.link_names), 5, 3)
    p_ee, r_ee = panda_kinematics().forward(q)
    site = panda_kinematics().site_pos_m
    for i in range(5):
        hand = _matrix(quats[-1, i])
        np.testing.assert_allclose(positions[-1, i] + hand @ site, p_ee[i], atol=1e-9)
        np.testing.assert_allclose(hand @ panda_kinematics().site_rot, r_ee[i], atol=1e-9)
    np.testing.assert_allclose(positions[0], 0.0)  # the base sits at the world origin


def test_panda_primitives_come_from_the_mjcf():
    model = scene.panda_model()
    assert model.link_names[0] == "link0" and model.link_names[-1] == "hand"
    kinds = {s.kind for shapes in model.primitives for s in shapes}
    assert kinds == {"capsule", "cylinder", "box"}
    link2 = model.primitives[2][0]  # fromto="0 0 0 0 -0.2 0": a capsule from the origin to (0, -0.2, 0)
    end = link2.translation_m + link2.length_m * _matrix(link2.quat_xyzw)[:, 2]
    np.testing.assert_allclose(end, [0.0, -0.2, 0.0], atol=1e-12)
    assert model.pad_half_size_m == (0.06, 0.005, 0.02)


def test_joints_are_checked_against_the_recorded_pose():
    model = scene.panda_model()
    q, _ = arm_path(3, np.full(3, 0.08))
    p, _ = panda_kinematics().forward(q[0])
    assert model.joints_match(q[0], p)
    assert not model.joints_match(q[0], p + [0.05, 0, 0])
    assert not model.joints_match(np.full(7, np.nan), p)
    assert not model.joints_match(np.zeros(6), p)


def test_object_without_tracking_touches_the_pad_at_contact_then_moves_with_it():
    n, k = 50, 20
    d = np.array([0.0, 1.0, 0.0])
    ee = np.stack([np.full(n, 0.47), -0.1 + 0.001 * np.arange(n), np.full(n, 0.035)], axis=1)
    down = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))  # hand pointing down: pad thickness along world y
    track = scene._pushed_object(ee, down, d, ObjectGeometry("box", (0.15, 0.15, 0.15)), k, None)
    np.testing.assert_allclose(track[k], [0.47, ee[k, 1] + 0.005 + 0.075, 0.075])
    np.testing.assert_allclose(track[:k], np.broadcast_to(track[k], (k, 3)))
    np.testing.assert_allclose(track[-1, 1] - track[k, 1], ee[-1, 1] - ee[k, 1])
