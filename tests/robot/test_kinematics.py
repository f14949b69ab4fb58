"""The numpy Panda model (read from the MJCF without MuJoCo) agrees with MuJoCo's own kinematics."""
from __future__ import annotations

import subprocess
import sys

import mujoco
import numpy as np
import pytest

from phypush_data.robot.kinematics import matrix_to_quat_xyzw, panda_kinematics, quat_wxyz_to_matrix
from phypush_data.sim.scene import ContactMode, SceneKind, load_scene


@pytest.fixture(scope="module")
def panda():
    scene = load_scene(SceneKind.PANDA, ContactMode.CONTACT)
    return scene, mujoco.MjData(scene.model)


def test_pose_and_jacobian_match_mujoco(panda):
    scene, data = panda
    model, kin = scene.model, panda_kinematics()
    site = model.site("ee").id
    rng = np.random.default_rng(0)
    lower, upper = model.jnt_range[:7].T
    for _ in range(20):
        q = rng.uniform(lower, upper)
        data.qpos[scene.robot_qpos] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        jp, jr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
        mujoco.mj_jacSite(model, data, jp, jr, site)
        p, rot, jac = kin.pose_and_jacobian(q)
        assert np.allclose(p, data.site_xpos[site], atol=1e-12)
        assert np.allclose(rot, data.site_xmat[site].reshape(3, 3), atol=1e-12)
        assert np.allclose(jac[:3], jp[:, scene.robot_dof], atol=1e-12)
        assert np.allclose(jac[3:], jr[:, scene.robot_dof], atol=1e-12)


def test_ee_twist_is_jacobian_times_joint_speed(panda):
    scene, data = panda
    model, kin = scene.model, panda_kinematics()
    site = model.site("ee").id
    rng = np.random.default_rng(1)
    q, qd = scene.q_start_rad + rng.normal(0, 0.1, 7), rng.normal(0, 0.5, 7)
    data.qpos[scene.robot_qpos], data.qvel[:] = q, 0.0
    data.qvel[scene.robot_dof] = qd
    mujoco.mj_forward(model, data)
    twist = np.zeros(6)
    mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_SITE, site, twist, 0)  # world frame, [ang, lin]
    p, quat, v, w = kin.ee_state(q, qd)
    assert np.allclose(v, twist[3:], atol=1e-10)
    assert np.allclose(w, twist[:3], atol=1e-10)
    mj_quat = np.zeros(4)
    mujoco.mju_mat2Quat(mj_quat, data.site_xmat[site])
    assert np.allclose(np.abs(quat @ mj_quat[[1, 2, 3, 0]]), 1.0, atol=1e-12)


def test_batched_call_equals_single_calls():
    kin = panda_kinematics()
    q = np.random.default_rng(2).uniform(-1, 1, (5, 7))
    p, rot, jac = kin.pose_and_jacobian(q)
    for i in range(5):
        pi, ri, ji = kin.pose_and_jacobian(q[i])
        assert np.array_equal(pi, p[i]) and np.array_equal(ri, rot[i]) and np.array_equal(ji, jac[i])


def test_quaternion_conversion_round_trips_including_half_turns():
    rng = np.random.default_rng(3)
    quats = rng.normal(size=(200, 4))
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    quats = np.vstack([quats, [[0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [1, 0, 0, 0]]])  # w x y z
    rot = quat_wxyz_to_matrix(quats)
    back = matrix_to_quat_xyzw(rot)  # x y z w, w >= 0
    assert np.allclose(np.abs(np.sum(back * quats[:, [1, 2, 3, 0]], axis=1)), 1.0, atol=1e-12)
    assert (back[:, 3] >= 0).all()


def test_start_pose_puts_the_pad_at_the_push_start_hand_down():
    scene = load_scene(SceneKind.PANDA, ContactMode.CONTACT)
    p, rot = panda_kinematics().forward(scene.q_start_rad)
    assert np.allclose(p, scene.ee_start_m, atol=1e-9)
    assert np.allclose(rot, np.diag([1.0, -1.0, -1.0]), atol=1e-9)  # pad pointing down
    lower, upper = scene.model.jnt_range[:7].T
    assert ((scene.q_start_rad > lower + 0.1) & (scene.q_start_rad < upper - 0.1)).all()


def test_kinematics_needs_no_mujoco():
    code = ("import sys; from phypush_data.robot.kinematics import panda_kinematics; import numpy as np;"
            "panda_kinematics().ee_state(np.zeros(7), np.zeros(7)); sys.exit('mujoco' in sys.modules)")
    assert subprocess.run([sys.executable, "-c", code], timeout=120).returncode == 0
