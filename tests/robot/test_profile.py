"""Robot profiles as data (issue 12, item 2): the TOML layout reads and writes back exactly, every
bad input is one ProfileError line naming the file and the key, values are validated wherever they
enter, and the flat-vector view that calibration optimises over maps back onto the profile."""
from __future__ import annotations

import dataclasses
from pathlib import Path
import math
import subprocess
import sys

import numpy as np
import pytest

from phypush_data.errors import InputError
from phypush_data.robot import profile as profile_module
from phypush_data.robot.profile import (
    DEFAULT_PROFILE_PATH,
    PARAMETERS,
    PROFILE_FORMAT,
    ProfileError,
    RobotProfile,
    default_profile,
    load_profile,
    parse_profile,
    save_profile,
    vector_bounds,
    vector_labels,
)

# The format tests mutate a fixed example (the hand-calibrated MJCF values of 3137fd3), so they do not
# depend on what a calibration puts into the shipped default.
DEFAULT_TEXT = (Path(__file__).resolve().parent / "example_profile.toml").read_text()
FITTED_ON = {"conditions": [{"name": "cube_0.498_rubber", "mass_kg": 0.498, "mu": 0.4334, "n_pushes": 10}],
             "tool": "phypush-data calibrate", "version": "0.0.test", "date": "2025-01-01",
             "scores": {"rmse_mm_s": 0.91, "leave_one_out_mm_s": [1.1, 1.3]}}


def _mutated(old: str, new: str) -> str:
    assert old in DEFAULT_TEXT, old
    return DEFAULT_TEXT.replace(old, new, 1)


def test_default_profile_is_the_shipped_file_with_every_parameter():
    p = default_profile()
    assert p.robot == "franka_panda" and p.fitted_on and p.fitted_on["tool"].startswith("phypush-data calibrate")
    assert [name for name, _ in p.values] == list(PARAMETERS)  # registry order
    assert p == load_profile(DEFAULT_PROFILE_PATH) and p is default_profile()  # read once
    for name, spec in PARAMETERS.items():
        value = p.get(name)
        assert (isinstance(value, float) if spec.size == 1 else value.shape == (spec.size,)), name
    # no latency, no filter; the real arm's steady speed is 1.5-2 % under the command (facts §5)
    assert (p.get("command_latency_s"), p.get("measurement_filter_s")) == (0.0, 0.0)
    assert 0.975 <= p.get("speed_scale") <= 0.99
    # the fitted AR(2) noise carries the real noise's lag correlations (facts §5: 0.34, 0.27, σ ≈ 2.2 mm/s)
    phi1, phi2 = p.get("noise_ar1"), p.get("noise_ar2")
    rho1 = phi1 / (1 - phi2)
    assert abs(rho1 - 0.34) < 0.02 and abs(phi1 * rho1 + phi2 - 0.27) < 0.02
    assert p.get("noise_sigma_mps") == pytest.approx(2.24e-3, rel=0.05)


def test_toml_text_round_trip_is_exact_with_provenance(tmp_path):
    odd = 0.1 + 0.2  # 0.30000000000000004: the text must carry every bit
    p = dataclasses.replace(default_profile().replace(joint_damping_nms_per_rad=[odd] * 7, speed_scale=0.984),
                            name="lab_b_panda", description="a \"quoted\" lab", fitted_on=FITTED_ON)
    path = save_profile(p, tmp_path / "lab_b.toml")
    back = load_profile(path)
    assert back == p and back.content_id() == p.content_id() and hash(back) == hash(p)
    assert back.get("joint_damping_nms_per_rad")[3] == odd and back.fitted_on == FITTED_ON
    assert RobotProfile.from_dict(p.to_dict()) == p
    # a vector is one line in the file: readable, diffable
    assert "value = [0.30000000000000004, 0.30000000000000004," in path.read_text()


def test_save_is_atomic_and_leaves_no_temp_files(tmp_path, monkeypatch):
    target = tmp_path / "p.toml"
    save_profile(default_profile(), target)
    before = target.read_bytes()

    def broken_replace(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(profile_module.os, "replace", broken_replace)
    with pytest.raises(ProfileError, match="cannot write"):
        save_profile(default_profile().replace(speed_scale=0.9), target)
    assert target.read_bytes() == before  # the old file is intact
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.toml"]  # and no temp file is left


BAD_FILES = [
    # (case, text, key named in the message, words of the message)
    ("unknown top-level key", 'colour = "red"\n' + DEFAULT_TEXT, ": colour: unknown key", "a profile has"),
    ("unknown parameter", DEFAULT_TEXT + '[parameters.joint_stiffness]\nvalue = 1.0\nunit = "N*m/rad"\n',
     "parameters.joint_stiffness", "unknown parameter"),
    ("unknown key in a parameter", _mutated('value = 0.005\nunit = "s"', 'value = 0.005\nunit = "s"\nnote = "x"'),
     "parameters.pad_solref_timeconst_s.note", "unknown key"),
    ("wrong unit", _mutated('unit = "N*m*s/rad"', 'unit = "N*m*s"'),
     "parameters.joint_damping_nms_per_rad.unit", "'N*m*s/rad'"),
    ("wrong unit (ms for s)", _mutated('value = 0.005\nunit = "s"', 'value = 5.0\nunit = "ms"'),
     "parameters.pad_solref_timeconst_s.unit", "'s'"),
    ("wrong size", _mutated("value = [0.3, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3]", "value = [0.3, 0.3, 0.3]"),
     "parameters.joint_armature_kgm2.value", "expected 7 numbers"),
    ("scalar for a vector", _mutated("value = [0.3, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3]", "value = 0.3"),
     "parameters.joint_armature_kgm2.value", "list of 7"),
    ("list for a scalar", _mutated("value = 0.005", "value = [0.005]"),
     "parameters.pad_solref_timeconst_s.value", "one number"),
    ("out of range", _mutated("value = 0.005", "value = 5.0"),
     "parameters.pad_solref_timeconst_s.value", "outside [0.004, 0.1]"),
    ("negative damping", _mutated("value = [4.0, 4.0, 4.0,", "value = [4.0, -4.0, 4.0,"),
     "parameters.joint_damping_nms_per_rad.value", "element 1"),
    ("NaN", _mutated("value = 0.47", "value = nan"), "parameters.cube_center_x_m.value", "not a finite"),
    ("inf in a vector", _mutated("value = [600.0, 600.0,", "value = [inf, 600.0,"),
     "parameters.impedance_kp_nm_per_rad.value", "not a finite"),
    ("a bool", _mutated("value = 1.0\nunit = \"1\"", "value = true\nunit = \"1\""),
     "parameters.speed_scale.value", "expected a number"),
    ("bad format string", _mutated(f'format = "{PROFILE_FORMAT}"', 'format = "phypush-robot-profile/2"'),
     "format", "phypush-robot-profile/1"),
    ("no format", _mutated(f'format = "{PROFILE_FORMAT}"\n', ""), "format", "missing"),
    ("missing parameter", _mutated('[parameters.command_latency_s]\nvalue = 0.0\nunit = "s"\n', ""),
     "parameters.command_latency_s", "missing"),
    ("unknown robot", _mutated('robot = "franka_panda"', 'robot = "ur5"'), "robot", "not a known robot"),
    ("unstable noise model", _mutated("value = 0.2806", "value = 1.5"), "noise_ar1", "stationary"),
    ("not TOML", DEFAULT_TEXT + "this is = = not toml\n", "not valid TOML", "line"),
]


@pytest.mark.parametrize(("case", "text", "key", "words"), BAD_FILES, ids=[c[0] for c in BAD_FILES])
def test_bad_profile_is_one_line_naming_file_and_key(tmp_path, case, text, key, words):
    path = tmp_path / "lab.toml"
    path.write_text(text)
    with pytest.raises(ProfileError) as info:
        load_profile(path)
    message = str(info.value)
    assert isinstance(info.value, InputError)  # the CLI's run_main turns it into exit 2
    assert "\n" not in message and message.startswith(f"{path}: ")
    assert key in message and words in message, message


def test_unreadable_file_is_a_profile_error(tmp_path):
    with pytest.raises(ProfileError, match="cannot read"):
        load_profile(tmp_path / "absent.toml")
    (tmp_path / "bin.toml").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(ProfileError, match="bin.toml"):
        load_profile(tmp_path / "bin.toml")


def test_values_are_validated_wherever_they_enter():
    p = parse_profile(DEFAULT_TEXT)  # the example: its numbers are known
    with pytest.raises(ProfileError, match="command_latency_s.value.*outside"):
        p.replace(command_latency_s=0.05)
    with pytest.raises(ProfileError, match="parameters.latency_s: unknown"):
        p.replace(latency_s=0.01)
    with pytest.raises(ProfileError, match="not a finite"):
        p.replace(speed_scale=math.nan)
    with pytest.raises(ProfileError, match="expected 7"):
        RobotProfile("x", "franka_panda", {**dict(p.values), "joint_armature_kgm2": (0.3,) * 6})
    with pytest.raises(ProfileError, match="fitted_on.when"):
        dataclasses.replace(p, fitted_on={"when": None})  # TOML cannot store it
    # a mapping is accepted and normalised to the registry order; ints become floats
    q = RobotProfile("x", "franka_panda", dict(reversed(p.values)))
    assert [n for n, _ in q.values] == list(PARAMETERS)
    r = p.replace(impedance_kp_nm_per_rad=[600, 600, 600, 600, 250, 150, 50])
    assert r == p and isinstance(r.values[3][1][0], float)


def test_flat_vector_view_for_optimisers():
    p = parse_profile(DEFAULT_TEXT)  # the example: its numbers are known
    names = ["joint_frictionloss_nm[2]", "impedance_kp_nm_per_rad", "speed_scale"]
    x = p.vector(names)
    assert x.shape == (9,) and x[0] == 1.0 and list(x[1:8]) == list(p.get("impedance_kp_nm_per_rad"))
    assert vector_labels(names)[:3] == ["joint_frictionloss_nm[2]", "impedance_kp_nm_per_rad[0]",
                                        "impedance_kp_nm_per_rad[1]"]
    lo, hi = vector_bounds(names)
    assert lo.shape == hi.shape == (9,) and (lo <= x).all() and (x <= hi).all()
    y = x.copy()
    y[0], y[8] = 0.0, 0.984  # joint3's friction off, a 1.6 % slow arm
    q = p.with_vector(names, y)
    assert np.array_equal(q.vector(names), y)
    assert q.get("joint_frictionloss_nm")[2] == 0.0 and q.get("speed_scale") == 0.984
    assert q.get("joint_armature_kgm2").tolist() == p.get("joint_armature_kgm2").tolist()  # others untouched
    with pytest.raises(ProfileError, match="outside"):
        p.with_vector(["speed_scale"], [2.0])
    with pytest.raises(ProfileError, match="element 7 outside 0..6"):
        p.vector(["joint_damping_nms_per_rad[7]"])  # 0-based: joint7 is [6]
    with pytest.raises(ProfileError, match="2 values for 1"):
        p.with_vector(["speed_scale"], [1.0, 1.0])


def test_hash_and_content_id_follow_the_values():
    p = default_profile()
    same = parse_profile(p.to_toml())
    assert same == p and hash(same) == hash(p) and len({p, same}) == 1
    cid = p.content_id()
    assert len(cid) == 16 and int(cid, 16) >= 0 and cid == same.content_id()
    assert p.replace(speed_scale=0.98).content_id() != cid
    # provenance is part of the document's id, not of the hash (a scene cache keys on physics)
    fitted = dataclasses.replace(p, fitted_on=FITTED_ON)
    assert fitted.content_id() != cid and hash(fitted) == hash(p)


def test_importing_profiles_never_loads_mujoco():
    code = "import sys, phypush_data.robot; sys.exit(1 if 'mujoco' in sys.modules else 0)"
    assert subprocess.run([sys.executable, "-c", code], timeout=120).returncode == 0
