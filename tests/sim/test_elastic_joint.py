"""Elastic joints (robot profile ``joint_stiffness_nm_per_rad``): the gear spring's physics, its
effect on a push, the profile's compatibility with files written before it existed, and a fit
recovering a known stiffness."""
from __future__ import annotations

import mujoco
import numpy as np
import pytest

from phypush_data.calibrate.fit import fit_profile, parse_parameters
from phypush_data.calibrate.simulation import SimRequest, simulate_traces
from phypush_data.robot import default_profile
from phypush_data.robot.profile import ProfileError, RobotProfile, load_profile, parse_profile, save_profile
from phypush_data.robot.randomization import parse_randomization
from phypush_data.sim.push import PushConfig, PushParams, simulate_pushes
from phypush_data.sim.scene import ContactMode, SceneKind, load_scene

ELASTIC = (0, 1, 2, 3)  # the four big joints


def _elastic(stiffness_nm_per_rad: float, damping: float = 5.0, profile: RobotProfile | None = None) -> RobotProfile:
    profile = profile or default_profile()
    k = np.zeros(7)
    k[list(ELASTIC)] = stiffness_nm_per_rad
    return profile.replace(joint_stiffness_nm_per_rad=k, joint_elastic_damping_nms_per_rad=np.where(k > 0, damping, 0.0))


def test_a_rigid_profile_compiles_no_extra_joint():
    rigid = load_scene(SceneKind.PANDA, ContactMode.CONTACT)
    elastic = load_scene(SceneKind.PANDA, ContactMode.CONTACT, _elastic(8000.0))
    assert len(rigid.elastic_joints) == 0
    assert elastic.model.njnt == rigid.model.njnt + len(ELASTIC)
    assert elastic.elastic_joints.tolist() == list(ELASTIC)
    springs = elastic.model.jnt_stiffness[elastic.model.dof_jntid[elastic.elastic_dof]]
    assert springs.tolist() == [8000.0] * len(ELASTIC)
    # the rotor stays on the motor hinge, the link side has none of it
    assert (elastic.model.dof_armature[elastic.elastic_dof] == 0).all()
    assert (elastic.model.dof_armature[elastic.robot_dof] == rigid.model.dof_armature[rigid.robot_dof]).all()


def test_a_static_load_deflects_each_gear_spring_by_torque_over_stiffness():
    """Hold the motors (impedance set-point fixed), push on the hand with 20 N, let it settle: every
    spring hinge turns by its joint torque / K, and the measured angle is motor + spring angle."""
    stiffness = 6000.0
    scene = load_scene(SceneKind.PANDA, ContactMode.CONTACT, _elastic(stiffness, damping=20.0))
    model = scene.model
    data = mujoco.MjData(model)
    data.qpos[scene.robot_qpos] = scene.q_start_rad
    mujoco.mj_forward(model, data)
    data.act[:] = scene.q_start_rad  # intvelocity: the activation is the set-point; ctrl 0 holds it
    hand = model.body("hand").id
    force_n = np.array([0.0, -20.0, 0.0])
    data.xfrc_applied[hand, :3] = force_n
    for _ in range(3000):  # 6 s at 2 ms: far past the slowest mode
        mujoco.mj_step(model, data)
    jacp = np.zeros((3, model.nv))
    mujoco.mj_jacBodyCom(model, data, jacp, None, hand)
    torque_nm = jacp[:, scene.elastic_dof].T @ force_n
    # passive forces: gravity is compensated, so the spring alone holds the joint torque
    deflection = data.qpos[scene.elastic_qpos]
    np.testing.assert_allclose(deflection, torque_nm / stiffness, rtol=0.03, atol=2e-6)
    assert np.abs(torque_nm).max() > 2.0  # a load that really deflects (≥ 0.3 mrad)
    q = scene.joint_positions(data.qpos[None])[0]
    np.testing.assert_array_equal(q[list(ELASTIC)], data.qpos[scene.robot_qpos][list(ELASTIC)] + deflection)


def _trace(profile: RobotProfile, mass_kg=1.2, mu=0.35) -> np.ndarray:
    config = PushConfig(profile=profile, mass_range_kg=(mass_kg, mass_kg), mu_range=(mu, mu), phase_jitter=False)
    (push,) = simulate_pushes(config, [PushParams(push_id=1, mass_kg=mass_kg, mu=mu)], nthread=1)
    assert push.ok, push.failure_reason
    return push.ee.linear_velocity_mps[:, 1]


def test_a_stiffer_gear_converges_to_the_rigid_push():
    rigid = _trace(default_profile())
    gaps = [np.sqrt(np.mean((_trace(_elastic(k)) - rigid) ** 2)) for k in (2000.0, 8000.0, 30000.0)]
    assert gaps[0] > 2e-3  # a soft gear changes the push by millimetres per second
    assert gaps[0] > gaps[1] > gaps[2]
    assert gaps[2] < 0.35 * gaps[0]
    # the approach barely changes: the springs start unloaded, and only the joint accelerations of
    # a straight EE line load them (≤ 0.3 mm/s, against 2 mm/s of real sensor noise)
    np.testing.assert_allclose(_trace(_elastic(2000.0))[:20], rigid[:20], atol=3e-4)


def test_profiles_without_the_elastic_parameters_still_read_and_keep_their_id(tmp_path):
    base = default_profile()
    doc = base.to_dict()
    assert "joint_stiffness_nm_per_rad" not in doc["parameters"]  # at its neutral value: left out
    assert base.get("joint_stiffness_nm_per_rad").tolist() == [0.0] * 7
    explicit = dict(doc, parameters=dict(doc["parameters"], joint_stiffness_nm_per_rad={
        "value": [0.0] * 7, "unit": "N*m/rad"}))
    assert RobotProfile.from_dict(explicit).content_id() == base.content_id()
    elastic = _elastic(5000.0)
    path = save_profile(elastic, tmp_path / "elastic.toml")
    back = load_profile(path)
    assert back.values == elastic.values and back.content_id() == elastic.content_id() != base.content_id()
    text = path.read_text()
    assert "[parameters.joint_stiffness_nm_per_rad]" in text
    with pytest.raises(ProfileError, match=r"joint_stiffness_nm_per_rad\.unit"):
        parse_profile(text.replace('"N*m/rad"', '"N*m"', 1))


def test_the_gear_stiffness_cannot_be_randomized():
    text = ('format = "phypush-randomization/1"\nname = "gear"\n[parameters.joint_stiffness_nm_per_rad]\n'
            'scale = [0.8, 1.2]\nunit = "1"\n')
    with pytest.raises(Exception, match="joint_stiffness_nm_per_rad.*cannot be randomized"):
        parse_randomization(text)


def test_a_fit_recovers_a_known_gear_stiffness():
    """Traces at K = 4000 N·m/rad are the "real" ones; a fit of the stiffness alone, started at 8000,
    must land within 10 %."""
    truth, start = _elastic(4000.0), _elastic(8000.0)
    requests = [SimRequest(0.5, 0.4, 0.08), SimRequest(1.5, 0.3, 0.08)]
    real = [s.traces_mps.mean(axis=0) for s in simulate_traces(truth, requests, phases=2, nthread=2)]

    def residuals(profile):
        sims = simulate_traces(profile, requests, phases=2, nthread=2)
        return [s.traces_mps.mean(axis=0) - r if len(s.traces_mps) else None for s, r in zip(sims, real)]

    result = fit_profile(start, parse_parameters(["joint_stiffness_nm_per_rad"], start), residuals, max_evals=30)
    fitted = result.profile.get("joint_stiffness_nm_per_rad")[0]
    assert fitted == pytest.approx(4000.0, rel=0.10)
    assert result.cost_mm2 < 0.05 * result.start_cost_mm2
