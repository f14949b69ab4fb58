"""The simulator reads robot profiles (issue 12, items 1-2): the default profile rebuilds today's
MJCF bit for bit and so today's pushes; a profile travels by value through PushConfig's dict; every
parameter changes a push (or is noise-only by design); and the loop parameters do what their
physics says: latency delays the applied command by whole physics steps, the measurement filter
lags the reported velocity by its time constant without touching the physics, and speed_scale sets
the steady speed."""
from __future__ import annotations

import dataclasses
import json

import mujoco
import numpy as np
import pytest

from phypush_data.errors import InputError
from phypush_data.robot.profile import PARAMETERS, default_profile, load_profile, save_profile
from phypush_data.robot.kinematics import ASSETS_DIR
from phypush_data.sim.push import PushConfig, PushParams, nominal_contact_s, simulate_pushes
from phypush_data.sim.scene import ContactMode, SceneKind, load_scene
from sim_cases import with_command_step

BASE = default_profile()
PUSH = PushParams(0, 1.3, 0.35, cube_offset_m=0.0004)
STEPS_PER_SAMPLE = 5  # 10 ms / 2 ms


def _raw_mjcf(scene: SceneKind, contact: ContactMode) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(ASSETS_DIR / f"{scene.value}_{contact.value}.xml"))


def _mjcf_profile():
    """A profile holding the values written in the MJCF, read from the compiled raw MJCF (the
    neutral loop; noise from the default, it never enters a plain simulation). Tests of the
    mechanism use it, so they hold after a calibration changes the shipped default."""
    m = _raw_mjcf(SceneKind.PANDA, ContactMode.CONTACT)
    cube = m.body_pos[m.body("cube").id]
    return BASE.replace(
        joint_armature_kgm2=m.dof_armature[:7], joint_damping_nms_per_rad=m.dof_damping[:7],
        joint_frictionloss_nm=m.dof_frictionloss[:7], impedance_kp_nm_per_rad=m.actuator_gainprm[:, 0],
        impedance_kd_nms_per_rad=-m.actuator_biasprm[:, 2], command_latency_s=0.0, measurement_filter_s=0.0,
        speed_scale=1.0, pad_solref_timeconst_s=m.geom_solref[m.geom("pusher").id, 0],
        cube_contact_solref_timeconst_s=m.geom_solref[m.geom("cube").id, 0], cube_center_x_m=cube[0], cube_center_y_m=cube[1])


def _push(profile=BASE, scene=SceneKind.PANDA, contact=ContactMode.CONTACT, params=PUSH):
    return simulate_pushes(PushConfig(scene=scene, contact=contact, profile=profile), [params], nthread=1)[0]


@pytest.mark.parametrize("scene", list(SceneKind), ids=[s.value for s in SceneKind])
@pytest.mark.parametrize("contact", list(ContactMode), ids=[c.value for c in ContactMode])
def test_the_mjcf_values_compile_to_the_mjcf_bit_for_bit(scene, contact):
    raw = _raw_mjcf(scene, contact)
    built = load_scene(scene, contact, _mjcf_profile()).model
    fields = [n for n in dir(raw) if not n.startswith("_") and isinstance(getattr(raw, n, None), np.ndarray)]
    assert len(fields) > 100
    assert [n for n in fields if not np.array_equal(getattr(raw, n), getattr(built, n), equal_nan=True)] == []
    assert load_scene(scene, contact) is load_scene(scene, contact, BASE)  # None means the default


def test_the_shipped_default_is_the_calibrated_profile():
    # The default is the profile `calibrate --fit` made on the real calibration pushes, not the
    # hand-calibrated MJCF: it says what it was fitted on, and it differs from the MJCF where it was fitted.
    assert BASE.fitted_on and len(BASE.fitted_on["conditions"]) == 5
    mjcf = _mjcf_profile()
    for name in BASE.fitted_on["parameters"]:
        base = name.split("[")[0]
        if not base.startswith("noise_"):
            assert not np.array_equal(BASE.get(base), mjcf.get(base)), name


# Computed with main at 3137fd3 (before profiles) for PUSH: contact index, v_y 5 samples after
# contact, sum of v_y and of the pushing force. The model comparison above is exact; these values
# catch a change of the loop. Tolerances allow other CPUs' last-bit differences only. (Measured
# once on the full outputs: 4 scene/mode pairs × 4 pushes, every array bit-identical to 3137fd3.)
TODAY = {
    (SceneKind.PANDA, ContactMode.CONTACT): (38, 0.06175169965140476, 8.217313114812903, 318.1863663642211),
    (SceneKind.PANDA, ContactMode.PLANAR): (38, 0.06227070127606607, 8.215937743023128, 321.92422963905864),
    (SceneKind.SLIDER, ContactMode.CONTACT): (38, 0.0757571771636313, 8.326177870338208, 317.4776284098064),
}


@pytest.mark.parametrize(("scene", "contact"), list(TODAY), ids=[f"{s.value}-{c.value}" for s, c in TODAY])
def test_the_mjcf_values_reproduce_todays_pushes(scene, contact):
    p = _push(_mjcf_profile(), scene=scene, contact=contact)
    v = p.ee.linear_velocity_mps[:, 1]
    ci, v5, v_sum, f_sum = TODAY[(scene, contact)]
    assert p.ok and p.contact_index == ci
    assert v[ci + 5] == pytest.approx(v5, abs=1e-10) and v.sum() == pytest.approx(v_sum, abs=1e-9)
    assert p.truth.push_force_n[:, 1].sum() == pytest.approx(f_sum, abs=1e-7)


def test_profile_round_trip_file_config_dict(tmp_path):
    lab = dataclasses.replace(BASE.replace(joint_frictionloss_nm=[0, 0, 0.4, 0, 0, 0, 0], speed_scale=0.984,
                                           command_latency_s=0.004),
                              name="lab_b", fitted_on={"conditions": ["a", "b"], "scores": {"rmse_mm_s": 0.9}})
    read = load_profile(save_profile(lab, tmp_path / "lab_b.toml"))
    config = PushConfig(profile=read, mass_range_kg=(0.5, 0.6))
    stored = json.loads(json.dumps(config.to_dict()))  # as a recording header carries it
    assert stored["profile"]["name"] == "lab_b" and stored["profile"]["parameters"]["speed_scale"]["value"] == 0.984
    back = PushConfig.from_dict(stored)
    assert back == config and back.profile == lab and back.profile.fitted_on == lab.fitted_on
    assert back.profile.content_id() == lab.content_id()
    # a config written before profiles existed reads at the default
    old = {k: v for k, v in PushConfig().to_dict().items() if k != "profile"}
    assert PushConfig.from_dict(old).profile == BASE
    with pytest.raises(InputError, match="profile must be a RobotProfile"):
        PushConfig(profile=stored["profile"])


# A clear change of each parameter, within its range.
CHANGES = {
    "joint_armature_kgm2": [1.0] * 7, "joint_damping_nms_per_rad": [8.0] * 7,
    "joint_frictionloss_nm": [0.0] * 7, "impedance_kp_nm_per_rad": [900, 900, 900, 900, 400, 250, 80],
    "impedance_kd_nms_per_rad": [70, 70, 70, 30, 30, 30, 15], "command_latency_s": 0.02,
    "measurement_filter_s": 0.02, "speed_scale": 0.98, "pad_solref_timeconst_s": 0.02,
    "cube_center_x_m": 0.52, "cube_center_y_m": 0.05,
    "noise_sigma_mps": 0.004, "noise_ar1": 0.5, "noise_ar2": 0.1,
    "cube_contact_solref_timeconst_s": 0.005, "joint_stiffness_nm_per_rad": [5000.0] * 4 + [0.0] * 3, "joint_elastic_damping_nms_per_rad": [20.0] * 7,
}
# What a parameter needs to act at all: the damping of a gear spring needs a spring.
CONTEXT = {"joint_elastic_damping_nms_per_rad": {"joint_stiffness_nm_per_rad": [5000.0] * 4 + [0.0] * 3}}


def test_every_parameter_is_covered():
    assert sorted(CHANGES) == sorted(PARAMETERS)


@pytest.mark.parametrize("name", list(CHANGES))
def test_each_parameter_changes_a_push_or_is_noise_only(name):
    base = BASE.replace(**CONTEXT.get(name, {}))
    ref, p = _push(base), _push(base.replace(**{name: CHANGES[name]}))
    assert p.ok
    n = min(p.ee.linear_velocity_mps.shape[0], ref.ee.linear_velocity_mps.shape[0])
    change = np.abs(p.ee.linear_velocity_mps[:n, 1] - ref.ee.linear_velocity_mps[:n, 1]).max()
    if PARAMETERS[name].group == "noise":
        # stored for randomization; a plain simulation stays noise-free and unchanged
        assert change == 0.0
    else:
        assert change > 2e-5, f"{name}: the push changed by only {change * 1e3:.4f} mm/s"


def test_slider_ignores_the_arm_parameters():
    slider = (SceneKind.SLIDER, ContactMode.CONTACT)
    arm = BASE.replace(**{k: v for k, v in CHANGES.items() if PARAMETERS[k].group == "arm"})
    assert load_scene(*slider, arm) is load_scene(*slider)
    assert np.array_equal(_push(arm, *slider).ee.linear_velocity_mps, _push(BASE, *slider).ee.linear_velocity_mps)
    # ... but not the scene ones
    assert load_scene(*slider, BASE.replace(pad_solref_timeconst_s=0.02)) is not load_scene(*slider)


def test_scenes_are_shared_by_profiles_differing_only_in_the_loop():
    loop = BASE.replace(command_latency_s=0.01, measurement_filter_s=0.01, speed_scale=0.99, noise_sigma_mps=0.001)
    assert load_scene(SceneKind.PANDA, ContactMode.CONTACT, loop) is load_scene(SceneKind.PANDA, ContactMode.CONTACT)
    other = BASE.replace(joint_damping_nms_per_rad=[5.0] * 7)
    model = load_scene(SceneKind.PANDA, ContactMode.CONTACT, other).model
    assert model.dof_damping[:7].tolist() == [5.0] * 7


def test_cube_pose_moves_the_push_start_with_it():
    ref = load_scene(SceneKind.PANDA, ContactMode.CONTACT)
    moved = load_scene(SceneKind.PANDA, ContactMode.CONTACT, BASE.replace(cube_center_x_m=0.52, cube_center_y_m=0.05))
    assert moved.cube_start_m[:2] == pytest.approx([0.52, 0.05], abs=1e-12)
    assert moved.ee_start_m - ref.ee_start_m == pytest.approx([0.05, 0.05, 0.0], abs=1e-12)
    assert nominal_contact_s(moved, 0.08) == pytest.approx(nominal_contact_s(ref, 0.08), abs=1e-12)  # same gap


def test_speed_scale_sets_the_steady_speed_and_keeps_the_nominal_command():
    neutral = BASE.replace(speed_scale=1.0)  # the default is calibrated to the real arm's 0.98
    ref, slow = _push(neutral), _push(neutral.replace(speed_scale=0.98))
    v_ref, v_slow = ref.ee.linear_velocity_mps[:, 1], slow.ee.linear_velocity_mps[:, 1]
    assert abs(v_slow[:3].mean() - 0.98 * 0.08) < 2e-4  # the steady start, before any transient
    pre = slice(0, ref.contact_index - 2)
    assert np.abs(v_slow[pre] - 0.98 * v_ref[pre]).max() < 2e-4  # all the way to the contact
    assert slow.contact_index >= ref.contact_index  # 2 % slower reaches the cube later
    assert np.allclose(slow.ee.cmd_linear_velocity_mps[:, 1], 0.08) and slow.header.commanded_speed_mps == 0.08



@pytest.mark.parametrize("latency_s", [0.0, 0.004, 0.006, 0.01, 0.016, 0.02])
def test_latency_applies_the_command_after_whole_physics_steps(monkeypatch, latency_s):
    profile = BASE.replace(command_latency_s=latency_s)
    at = 10
    plain = _push(profile)
    with monkeypatch.context() as m:
        with_command_step(m, at)
        stepped = _push(profile)
    differs = np.flatnonzero((stepped.ee.joint_velocity_radps != plain.ee.joint_velocity_radps).any(axis=1))
    # the command of sample `at` first acts in physics step at·5 + d; record j is the state after
    # step (j + 1)·5, so the first record it can change is at − 1 + ceil((d + 1) / 5)
    delay_steps = round(latency_s / 0.002)
    assert differs[0] == at - 1 + -(-(delay_steps + 1) // STEPS_PER_SAMPLE)


def test_latency_keeps_the_period_means_of_the_forces_exact():
    # the control switches inside a period: Newton must still hold on the bin-averaged signals
    p = _push(BASE.replace(command_latency_s=0.006))
    start = p.contact_index - 3
    tr, window = p.truth, slice(start, start + 30)
    ma = PUSH.mass_kg * tr.com_acceleration_mps2[window]
    scale = np.abs(tr.push_force_n[window]).max()
    assert np.sqrt(np.mean(np.sum((tr.net_force_n[window] - ma) ** 2, axis=1))) < 0.02 * scale


def _dip_centroid_s(v: np.ndarray, contact: int) -> float:
    """Time centroid of the dip below the pre-contact speed (a low-pass conserves the dip's area and
    moves its centroid by exactly its mean delay, τ)."""
    before = v[contact - 8:contact - 2].mean()
    seg = slice(contact - 5, contact + 50)
    depth = before - v[seg]
    return float((depth * np.arange(len(v))[seg]).sum() / depth.sum() * 0.01)


def test_measurement_filter_lags_the_reported_velocity_only():
    tau = 0.01
    params = [PushParams(0, 1.0, 0.4), PushParams(1, 2.0, 0.3)]
    ref = simulate_pushes(PushConfig(profile=BASE), params, nthread=1)
    filt = simulate_pushes(PushConfig(profile=BASE.replace(measurement_filter_s=tau)), params, nthread=1)
    for a, b in zip(ref, filt):
        # the physics and the object's signals are untouched: only the robot's report is filtered
        assert np.array_equal(a.ee.position_m, b.ee.position_m)
        assert np.array_equal(a.truth.net_force_n, b.truth.net_force_n)
        assert a.contact_index == b.contact_index
        va, vb = a.ee.linear_velocity_mps[:, 1], b.ee.linear_velocity_mps[:, 1]
        # the filter starts settled on the steady motion (the joints' own first-step settling,
        # e.g. joint 3 sticking, is lagged by 0.02 mm/s at most)
        assert np.abs(va[:5] - vb[:5]).max() < 5e-5
        shift = _dip_centroid_s(vb, a.contact_index) - _dip_centroid_s(va, a.contact_index)
        assert 0.8 * tau < shift < 1.2 * tau
        assert np.argmin(vb) >= np.argmin(va) + 1  # the minimum comes later, and is shallower
        assert vb.min() > va.min()
