"""Domain randomization (issue 12, item 3): `record sim --randomize R.toml` draws per push, inside one
batch, a pure function of (seed, push id) for any worker count or batch composition; every drawn
quantity is really applied (the per-simulation model is what MjSpec compiles, a randomized push is
bit-identical to a plain one at its drawn profile, and the physics shows each draw); noise reaches
only the measured EE velocity; plain `record sim` is untouched; bad files are one line, exit 2."""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import mujoco
import numpy as np
import pytest

from phypush_cli.data import main as data_main
from phypush_data.recording import read_recording
from phypush_data.robot.profile import load_profile
from phypush_data.robot.randomization import (
    DEFAULT_RANDOMIZATION_PATH,
    RandomizationError,
    load_randomization,
    parse_randomization,
)
from phypush_data.sim import randomize
from phypush_data.sim.generate import GenerateConfig, generate, shard_path
from phypush_data.robot.kinematics import ASSETS_DIR
from phypush_data.sim.push import PushConfig, PushParams, nominal_contact_s, sample_push_params, simulate_pushes
from phypush_data.sim.scene import ContactMode, SceneKind, load_scene
from sim_cases import with_command_step

# The mechanism tests run at the hand-calibrated MJCF values (speed_scale 1, the MJCF's dynamics), so
# a compiled model can be compared with the raw MJCF and speeds with the command, whatever the
# calibration puts into the shipped default.
BASE = load_profile(Path(__file__).resolve().parents[1] / "robot" / "example_profile.toml")
HEAD = 'format = "phypush-randomization/1"\nname = "test"\n'


def _file(body: str, sensor_noise: bool = False) -> str:
    return HEAD + f"sensor_noise = {'true' if sensor_noise else 'false'}\n" + body


def _entry(name: str, kind: str, lo, hi, unit: str, section: str = "parameters", extra: str = "") -> str:
    return f"[{section}.{name}]\n{kind} = [{json.dumps(lo)}, {json.dumps(hi)}]\nunit = \"{unit}\"\n{extra}\n"


# Everything that is a model field or a loop value, wide enough to matter (no cube, no noise).
PHYSICS = parse_randomization(_file(
    _entry("joint_armature_kgm2", "scale", 0.5, 1.5, "1")
    + _entry("joint_damping_nms_per_rad", "scale", 0.5, 1.5, "1")
    + _entry("joint_frictionloss_nm", "range", 0.0, [1, 1, 2, 1, 1, 1, 1], "N*m")
    + _entry("impedance_kp_nm_per_rad", "scale", 0.7, 1.3, "1", extra='joints = "shared"')
    + _entry("impedance_kd_nms_per_rad", "scale", 0.7, 1.3, "1", extra='distribution = "log-uniform"')
    + _entry("pad_solref_timeconst_s", "range", 0.004, 0.02, "s")
    + _entry("cube_contact_solref_timeconst_s", "range", 0.005, 0.05, "s")
    + _entry("command_latency_s", "range", 0.0, 0.02, "s")
    + _entry("measurement_filter_s", "range", 0.0, 0.02, "s")
    + _entry("speed_scale", "range", 0.95, 1.05, "1")))


def _params(config: PushConfig, seed: int, n: int, start: int = 0) -> list[PushParams]:
    return [sample_push_params(config, seed, i) for i in range(start, start + n)]


# -- the file ----------------------------------------------------------------------------------------
def test_the_default_file_is_shipped_modest_and_valid():
    r = load_randomization("default")
    assert r == load_randomization(DEFAULT_RANDOMIZATION_PATH) and r.sensor_noise
    r.check(BASE, cube_edge_m=0.15)  # every draw inside the parameters' ranges
    for spec in r.ranges:
        if spec.kind == "scale":
            assert 0.5 <= min(spec.lo) and max(spec.hi) <= 1.5, spec.name
    assert r.get("command_latency_s").hi == (0.01,) and r.get("speed_scale").lo == (0.975,)
    assert r.get("cube_edge_m").lo == (0.14,) and r.get("cube_edge_m").hi == (0.16,)
    assert r.get("cube_center_x_m") is None and r.get("cube_center_y_m") is None
    assert PushConfig(profile=BASE, randomization=r).to_dict()["randomization"] == r.to_dict()
    assert parse_randomization(json_to_toml_free(r)) == r  # to_dict reads back to the same thing


def json_to_toml_free(r) -> str:
    """The dict form written back as TOML by hand (no writer needed for the test)."""
    import tomli_w

    return tomli_w.dumps(r.to_dict())


BAD = {
    "unknown top key": (HEAD + "colour = 1\n", "colour: unknown key"),
    "unknown entry key": (_file(_entry("speed_scale", "range", 0.97, 0.99, "1", extra="sigma = 1")),
                          "parameters.speed_scale.sigma: unknown key"),
    "unknown parameter": (_file(_entry("joint_stiffness", "scale", 0.9, 1.1, "1")), "joint_stiffness: unknown"),
    "unit mismatch": (_file(_entry("command_latency_s", "range", 0, 10, "ms")), "'ms', but this range is in 's'"),
    "scale with a unit": (_file(_entry("joint_damping_nms_per_rad", "scale", 0.9, 1.1, "N*m*s/rad")),
                          "a scale is a dimensionless factor"),
    "empty range": (_file(_entry("speed_scale", "range", 0.98, 0.98, "1")), "empty range"),
    "no bounds": (_file('[parameters.speed_scale]\nrange = []\nunit = "1"\n'), "empty range"),
    "inverted range": (_file(_entry("speed_scale", "range", 0.99, 0.97, "1")), "inverted range"),
    "inverted joint": (_file(_entry("joint_damping_nms_per_rad", "range", [1, 1, 5, 1, 1, 1, 1], 4, "N*m*s/rad")),
                       "element 2"),
    "outside the bounds": (_file(_entry("command_latency_s", "range", 0.0, 0.05, "s")), "outside the parameter's range"),
    "scale outside the bounds": (_file(_entry("joint_damping_nms_per_rad", "scale", 0.5, 30, "1")),
                                 "outside [0, 100]"),
    "cube pose": (_file(_entry("cube_center_x_m", "range", 0.45, 0.5, "m")), "cannot be randomized"),
    "log-uniform from zero": (_file(_entry("command_latency_s", "range", 0.0, 0.01, "s",
                                           extra='distribution = "log-uniform"')), "log-uniform needs lo > 0"),
    "non-stationary noise": (_file(_entry("noise_ar1", "range", 0.2, 1.5, "1")), "not stationary"),
    "edge outside": (_file(_entry("cube_edge_m", "range", 0.05, 0.15, "m", section="object")), "outside"),
    "wrong format": ('format = "phypush-randomization/9"\nname = "x"\n', "is not a format this build reads"),
    "not toml": ("format = = 1", "not valid TOML"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_randomization_files_are_one_line_and_exit_2(tmp_path, capsys, case):
    text, message = BAD[case]
    path = tmp_path / "r.toml"
    path.write_text(text)
    code = data_main(["record", "sim", "--n", "2", "--out", str(tmp_path / "out"), "--randomize", str(path),
                      "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "\n" not in err and message in err and str(path) in err, err
    assert not (tmp_path / "out").exists()  # refused before anything was written


def test_the_slider_refuses_arm_parameters(tmp_path, capsys):
    code = data_main(["record", "sim", "--n", "2", "--out", str(tmp_path / "o"), "--randomize", "default",
                      "--scene", "slider", "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "\n" not in err and "has no arm" in err
    with pytest.raises(RandomizationError, match="has no arm"):
        PushConfig(profile=BASE, scene=SceneKind.SLIDER, randomization=load_randomization("default"))


# -- determinism ----------------------------------------------------------------------------------
def test_labels_are_those_of_a_plain_run_and_draws_depend_on_seed_and_id_only():
    plain, rand = PushConfig(profile=BASE), PushConfig(profile=BASE, randomization=load_randomization("default"))
    for i in (0, 7, 300):
        a, b = sample_push_params(plain, 5, i), sample_push_params(rand, 5, i)
        assert (a.mass_kg, a.mu, a.cube_offset_m) == (b.mass_kg, b.mu, b.cube_offset_m)
        assert a.randomized is None and b.randomized == sample_push_params(rand, 5, i).randomized
    # an entry's draw does not depend on which other entries the file has
    only = parse_randomization(_file(_entry("speed_scale", "range", 0.975, 0.995, "1")))
    d_all = sample_push_params(rand, 5, 7).randomized.profile.get("speed_scale")
    d_one = sample_push_params(PushConfig(profile=BASE, randomization=only), 5, 7).randomized.profile.get("speed_scale")
    assert d_all == d_one


def test_shards_are_byte_identical_for_any_worker_count_and_pushes_for_any_shard_size(tmp_path):
    push = PushConfig(profile=BASE, randomization=load_randomization("default"))
    config = GenerateConfig(push=push, n_pushes=5, seed=9, shard_size=3)
    generate(tmp_path / "w1", config, workers=1)
    generate(tmp_path / "w2", config, workers=2)
    for k in range(config.n_shards):
        assert shard_path(tmp_path / "w1", k).read_bytes() == shard_path(tmp_path / "w2", k).read_bytes()
    generate(tmp_path / "s2", dataclasses.replace(config, shard_size=2), workers=2)

    def pushes(folder, n_shards):
        return [p for k in range(n_shards) for p in read_recording(shard_path(folder, k)).pushes]

    a, b = pushes(tmp_path / "w1", 2), pushes(tmp_path / "s2", 3)
    assert [p.header for p in a] == [p.header for p in b] and all(p.header.randomized for p in a)
    for x, y in zip(a, b):
        assert np.array_equal(x.ee.linear_velocity_mps, y.ee.linear_velocity_mps)
        assert np.array_equal(x.truth.net_force_n, y.truth.net_force_n)
    session = read_recording(shard_path(tmp_path / "w1", 0)).session
    stored = json.loads(session.settings["sim"])["generation"]["push"]
    assert stored["randomization"]["name"] == "franka_panda_default_randomization"
    assert "randomized (franka_panda_default_randomization)" in session.notes


def test_plain_configs_carry_no_randomization():
    d = PushConfig(profile=BASE).to_dict()
    assert "randomization" not in d and PushConfig.from_dict(d).randomization is None
    assert PushConfig(profile=BASE).duration_s == 1.08  # as before randomization existed
    p = simulate_pushes(PushConfig(profile=BASE), [PushParams(0, 1.0, 0.4)], seed=1, nthread=1)[0]
    assert p.header.randomized == ()


# -- each quantity is applied -------------------------------------------------------------------------
@pytest.mark.parametrize("contact", list(ContactMode), ids=[c.value for c in ContactMode])
def test_a_randomized_push_is_a_plain_push_at_its_drawn_profile_bit_for_bit(contact):
    # gains, joint dynamics, pad, latency, filter and speed scale, all per push in one batch
    config = PushConfig(profile=BASE, randomization=PHYSICS, contact=contact, duration_s=1.2)
    params = _params(config, 1, 4)
    batch = simulate_pushes(config, params, seed=1, nthread=2)
    delays = {round(p.randomized.profile.get("command_latency_s") / 0.002) for p in params}
    assert len(delays) >= 3  # several latencies in one batch
    for p, got in zip(params, batch):
        plain = PushConfig(profile=p.randomized.profile, contact=contact, duration_s=1.2)
        ref = simulate_pushes(plain, [dataclasses.replace(p, randomized=None)], seed=1, nthread=1)[0]
        assert got.ok and got.contact_index == ref.contact_index
        for name in ("linear_velocity_mps", "joint_velocity_radps", "position_m", "cmd_linear_velocity_mps"):
            assert np.array_equal(getattr(got.ee, name), getattr(ref.ee, name)), name
        assert np.array_equal(got.truth.push_force_n, ref.truth.push_force_n)
        assert [v.name for v in got.header.randomized][:7] == [f"joint_armature_kgm2[{i}]" for i in range(7)]


@pytest.mark.parametrize("contact", list(ContactMode), ids=[c.value for c in ContactMode])
def test_the_per_simulation_model_is_what_mjspec_compiles_for_the_drawn_cube(contact):
    scene = load_scene(SceneKind.PANDA, contact, BASE)
    config = PushConfig(profile=BASE, contact=contact, randomization=parse_randomization(_file(
        _entry("cube_edge_m", "range", 0.12, 0.18, "m", section="object"))))
    params = _params(config, 2, 2)
    mass, mu = np.array([0.7, 2.1]), np.array([0.3, 0.5])
    batch = scene.new_batch(2, 1)
    scene.apply_labels(batch, mass, mu)
    bd = randomize.batch_draws(scene, BASE, [p.randomized for p in params])
    assert bd.drawn == {"cube_edge_m"}
    randomize.apply_model(scene, batch, bd, mass)
    for i, p in enumerate(params):
        half = p.randomized.cube_edge_m / 2
        spec = mujoco.MjSpec.from_file(str(ASSETS_DIR / f"panda_{contact.value}.xml"))
        spec.geom("cube").size = [half] * 3
        if contact is ContactMode.PLANAR:  # no table contact: the body itself is seated on the table
            body = spec.body("cube")
            pos = body.pos.copy()
            pos[2] = half
            body.pos = pos
        compiled = spec.compile()
        ref_scene = dataclasses.replace(scene, model=compiled, cube_half_size_m=compiled.geom_size[scene.cube_geom].copy())
        ref = ref_scene.new_batch(1, 1)
        ref_scene.apply_labels(ref, mass[i:i + 1], mu[i:i + 1])
        got, want = batch.get_model(i), ref.get_model(0)
        fields = [n for n in dir(want) if not n.startswith("_") and isinstance(getattr(want, n, None), np.ndarray)]
        assert [n for n in fields if not np.array_equal(getattr(got, n), getattr(want, n), equal_nan=True)] == []


def test_steady_speed_follows_the_drawn_speed_scale():
    config = PushConfig(profile=BASE, randomization=parse_randomization(_file(_entry("speed_scale", "range", 0.9, 1.1, "1"))))
    params = _params(config, 3, 4)
    plain = simulate_pushes(PushConfig(profile=BASE), [dataclasses.replace(p, randomized=None) for p in params], nthread=2)
    for p, push, ref in zip(params, simulate_pushes(config, params, seed=3, nthread=2), plain):
        scale = p.randomized.profile.get("speed_scale")
        assert abs(push.ee.linear_velocity_mps[:3, 1].mean() - 0.08 * scale) < 2e-4  # the steady start
        # all the way to the contact, the motion is the plain one's × scale (the plain push itself
        # sags 0.5 mm/s under the command as the arm's pose changes)
        pre = slice(0, min(push.contact_index, ref.contact_index) - 2)
        v, v_ref = push.ee.linear_velocity_mps[pre, 1], ref.ee.linear_velocity_mps[pre, 1]
        assert np.abs(v - scale * v_ref).max() < 2e-4
        assert np.allclose(push.ee.cmd_linear_velocity_mps[:, 1], 0.08)  # the log shows the nominal command


def test_the_drawn_cube_edge_shows_in_geometry_contact_time_and_rest_height():
    scene = load_scene(SceneKind.PANDA, ContactMode.CONTACT, BASE)
    config = PushConfig(profile=BASE, phase_jitter=False, randomization=parse_randomization(_file(
        _entry("cube_edge_m", "range", 0.10, 0.20, "m", section="object"))))
    params = _params(config, 4, 4)
    pushes = simulate_pushes(config, params, seed=4, nthread=2)
    h0, v = scene.cube_half_size_m[0], 0.08
    for p, push in zip(params, pushes):
        edge = p.randomized.cube_edge_m
        assert push.ok and push.header.geometry.size_m == (edge,) * 3
        # the centre stays: a smaller cube's near face is farther, so the pad touches it later
        t_contact = nominal_contact_s(scene, v) + (h0 - edge / 2) / v
        assert abs(push.contact_index - t_contact / 0.01) <= 1.5
        assert abs(push.truth.position_m[0, 2] - edge / 2) < 1.5e-3  # seated on the table
    order = np.argsort([p.randomized.cube_edge_m for p in params])
    assert list(np.array([q.contact_index for q in pushes])[order]) == sorted((q.contact_index for q in pushes),
                                                                             reverse=True)
    # planar: the same geometry, the body seated at its own half-edge
    planar = dataclasses.replace(config, contact=ContactMode.PLANAR, duration_s=None)
    q = simulate_pushes(planar, params[:1], seed=4, nthread=1)[0]
    assert q.ok and q.header.geometry.size_m == (params[0].randomized.cube_edge_m,) * 3
    assert q.truth.position_m[0, 2] == pytest.approx(params[0].randomized.cube_edge_m / 2, abs=1e-12)


NOISE_TEXT = _entry("noise_sigma_mps", "scale", 0.5, 1.5, "1")


def test_noise_has_the_drawn_sigma_and_the_ar_model_and_touches_only_the_measured_velocity():
    noisy = PushConfig(profile=BASE, duration_s=4.0, randomization=parse_randomization(_file(NOISE_TEXT, sensor_noise=True)))
    clean = dataclasses.replace(noisy, randomization=parse_randomization(_file(NOISE_TEXT)))
    params = _params(noisy, 5, 4)
    a = simulate_pushes(noisy, params, seed=5, nthread=2)
    b = simulate_pushes(clean, _params(clean, 5, 4), seed=5, nthread=2)
    rho1 = BASE.get("noise_ar1") / (1 - BASE.get("noise_ar2"))  # 0.340
    lag1 = []
    for p, x, y in zip(params, a, b):
        assert np.array_equal(x.truth.net_force_n, y.truth.net_force_n) and np.array_equal(x.ee.position_m, y.ee.position_m)
        assert np.array_equal(x.ee.joint_velocity_radps, y.ee.joint_velocity_radps)
        noise = x.ee.linear_velocity_mps - y.ee.linear_velocity_mps
        assert np.abs(noise[:, [0, 2]]).max() == 0.0  # along the push axis only
        sigma = p.randomized.profile.get("noise_sigma_mps")
        steady = x.ee.linear_velocity_mps[150:, 1]  # 2.5 s of steady sliding, long after the impact
        assert abs(steady.std() / sigma - 1) < 0.2
        e = noise[:, 1]
        assert abs(e.std() / sigma - 1) < 0.2
        lag1.append(np.corrcoef(e[:-1], e[1:])[0, 1])
        names = [v.name for v in x.header.randomized]
        assert names == ["noise_sigma_mps", "noise_ar1", "noise_ar2"]  # drawn, then the model applied
    assert abs(np.mean(lag1) - rho1) < 0.1
    assert y.header.randomized[0].name == "noise_sigma_mps" and len(y.header.randomized) == 1  # no noise: no model



def test_each_push_applies_its_own_latency_in_whole_physics_steps(monkeypatch):
    config = PushConfig(profile=BASE, randomization=parse_randomization(_file(_entry("command_latency_s", "range", 0.0, 0.02, "s"))))
    params = _params(config, 6, 5)
    plain = simulate_pushes(config, params, seed=6, nthread=2)
    with monkeypatch.context() as m:
        with_command_step(m, 10)
        stepped = simulate_pushes(config, params, seed=6, nthread=2)
    for p, a, b in zip(params, plain, stepped):
        d = round(p.randomized.profile.get("command_latency_s") / 0.002)
        differs = np.flatnonzero((a.ee.joint_velocity_radps != b.ee.joint_velocity_radps).any(axis=1))
        # the command of sample 10 first enters the set-point in physics step 50 + d (0-based); the
        # intvelocity activation integrates it at the end of that step, so the first force it moves
        # is step 51 + d's, and record j holds the state after step 5 (j + 1)
        assert differs[0] == 10 - 1 + -(-(d + 2) // 5)
    assert {round(p.randomized.profile.get("command_latency_s") / 0.002) % 5 for p in params} >= {1, 4}


def _dip_centroid_s(v: np.ndarray, contact: int) -> float:
    """Time centroid of the dip below the pre-contact speed (a first-order low-pass moves it by τ)."""
    before = v[contact - 8:contact - 2].mean()
    seg = slice(contact - 5, contact + 90)
    depth = before - v[seg]
    return float((depth * np.arange(len(v))[seg]).sum() / depth.sum() * 0.01)


def test_each_push_filters_its_reported_velocity_with_its_own_time_constant():
    config = PushConfig(profile=BASE, duration_s=1.5, randomization=parse_randomization(_file(
        _entry("measurement_filter_s", "range", 0.005, 0.02, "s"))))
    # labels whose dip recovers inside the centroid's window (a high μ·m keeps a sag past it)
    params = [dataclasses.replace(p, mass_kg=m, mu=mu, cube_offset_m=0.0)
              for p, (m, mu) in zip(_params(config, 8, 3), [(1.0, 0.4), (2.0, 0.3), (1.5, 0.25)])]
    filtered = simulate_pushes(config, params, seed=8, nthread=2)
    plain = simulate_pushes(PushConfig(profile=BASE, duration_s=1.5), [dataclasses.replace(p, randomized=None) for p in params],
                            nthread=2)
    for p, a, b in zip(params, filtered, plain):
        tau = p.randomized.profile.get("measurement_filter_s")
        assert np.array_equal(a.ee.position_m, b.ee.position_m) and np.array_equal(a.truth.net_force_n, b.truth.net_force_n)
        shift = _dip_centroid_s(a.ee.linear_velocity_mps[:, 1], b.contact_index) - \
            _dip_centroid_s(b.ee.linear_velocity_mps[:, 1], b.contact_index)
        assert 0.8 * tau < shift < 1.2 * tau
