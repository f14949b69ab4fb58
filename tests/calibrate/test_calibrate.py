"""`phypush-data calibrate`: the window rule and metrics on traces whose answer is known, the noise
model, bad input, and the fit recovering a known perturbation of the profile.

No real robot data here: the "real" pushes are simulated at a perturbed profile (armature × 1.3,
joint-3 friction × 0.7), at random contact phases and with sensor noise, and written as the
published CSV layout (tests/real/franka_layout.py) and as labelled MCAP recordings."""
from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "real"))
from franka_layout import Run, make_folder, write_ground_truth, write_run  # noqa: E402

from phypush_cli.data import main as data_main  # noqa: E402
from phypush_data.calibrate import (NoiseModel, TraceRule, compare_condition, cut_trace,  # noqa: E402
                                    load_conditions, trace_features)
from phypush_data.calibrate.report import corrected_gap_mps  # noqa: E402
from phypush_data.window import locate_window, trailing_mean  # noqa: E402
from phypush_data.real.franka_csv import import_folder  # noqa: E402
from phypush_data.recording import Recorder  # noqa: E402
from phypush_data.records import Labels, MassSource, MuSource, SessionInfo, Source  # noqa: E402
from phypush_data.robot import load_profile  # noqa: E402

# The fit starts from, and perturbs, a fixed example profile (the hand-calibrated MJCF values, joint-3
# friction 1 N·m), so the test does not depend on what a calibration puts into the shipped default.
START_PATH = Path(__file__).resolve().parents[1] / "robot" / "example_profile.toml"
START = load_profile(START_PATH)

RULE = TraceRule()
TRUE_ARMATURE_FACTOR, TRUE_FRICTION_FACTOR = 1.3, 0.7


def _step_trace(n=200, contact=100, pre=0.08, dip=0.01, plateau=10, rise=10, overshoot=0.003):
    """pre, then at ``contact`` a drop to pre − dip held for ``plateau`` samples, a linear rise to
    pre + overshoot over ``rise`` samples, and back to pre."""
    v = np.full(n, pre)
    v[contact:contact + plateau] = pre - dip
    v[contact + plateau:contact + plateau + rise] = np.linspace(pre - dip, pre + overshoot, rise + 1)[1:]
    v[contact + plateau + rise:contact + plateau + rise + 5] = pre + overshoot
    return v


# -- the rule and the metrics, on known answers ---------------------------------------------------------
def test_cut_trace_is_the_converters_window_and_smoothing():
    rng = np.random.default_rng(0)
    v = _step_trace() + 1e-4 * rng.standard_normal(200)
    t = cut_trace(v, RULE)
    loc = locate_window(v)
    assert (t.contact_index, t.start) == (loc.contact_index, loc.start) == (100, 97)
    np.testing.assert_array_equal(t.values_mps, trailing_mean(v[:loc.stop], 3)[loc.start - 20:loc.stop])
    assert len(t.values_mps) == RULE.length == 80


def test_trace_features_of_a_known_shape():
    v = _step_trace(plateau=10, rise=10, overshoot=0.003)
    f = trace_features(cut_trace(v, TraceRule(smoothing_samples=1)).values_mps, TraceRule(smoothing_samples=1))
    assert f.pre_contact_mps == pytest.approx(0.08)
    assert f.slowdown_mps == pytest.approx(0.0)
    assert f.dip_mps == pytest.approx(0.01) and f.dip_time_s == pytest.approx(0.0)
    # within 25 % of the dip above the minimum: the 10 held samples, and the first rise sample
    # (0.07 + 0.013/10 = 0.0713 ≤ 0.0725)
    assert f.plateau_s == pytest.approx(0.11)
    # half the dip (0.075) is passed at rise sample 4 (0.07 + 4·0.0013 = 0.0752): 10 + 3 samples on
    assert f.half_recovery_s == pytest.approx(0.13)
    assert f.overshoot_mps == pytest.approx(0.003) and f.overshoot_time_s == pytest.approx(0.19)
    assert f.end_mps == pytest.approx(0.08)


def test_report_metrics_on_synthetic_traces():
    base = cut_trace(_step_trace(), RULE).values_mps
    s = 0.002
    real = np.array([base + s, base - s, base + s, base - s])  # mean = base, per-sample std s·√(4/3)
    sim = {"nominal": np.array([base + 0.003]), "mu_minus": np.array([base + 0.004]),
           "mu_plus": np.array([base + 0.0025]), "mass_plus": np.array([base + 0.006])}
    r = compare_condition("toy", 0.5, 0.3, real, sim, RULE)
    sigma = s * np.sqrt(4 / 3)
    assert r.rmse_mps == pytest.approx(0.003)
    assert r.sigma_mps == pytest.approx(sigma)
    assert r.noise_floor_mps == pytest.approx(sigma / 2)
    assert r.corrected_gap_mps == pytest.approx(np.sqrt(0.003 ** 2 - sigma ** 2 / 4))
    assert r.sensitivity_mps == pytest.approx({"mu_minus": 0.001, "mu_plus": 0.0005, "mass_plus": 0.003})
    assert r.ratio == pytest.approx(r.corrected_gap_mps / 0.0005)  # the smaller μ change
    d = r.to_dict()
    assert d["rmse_mm_s"] == pytest.approx(3.0) and len(d["traces_mm_s"]["real_mean"]) == 80
    # before contact only: here the same constant offset
    assert r.lead_rmse_mps == pytest.approx(0.003) and d["lead_rmse_mm_s"] == pytest.approx(3.0)
    lead_only = {**sim, "nominal": sim["nominal"] - 0.003 * (np.arange(80) >= RULE.window.start)}
    assert compare_condition("toy", 0.5, 0.3, real, lead_only, RULE).lead_rmse_mps == pytest.approx(0.003)
    assert compare_condition("toy", 0.5, 0.3, real, lead_only, RULE).rmse_mps == pytest.approx(0.0, abs=1e-12)
    assert corrected_gap_mps(0.001, 0.004, 4) == 0.0  # a gap inside the noise floor is none


def test_noise_model_fit_recovers_its_parameters():
    truth = NoiseModel(2.2e-3, 0.28, 0.18)
    x = truth.sample(np.random.default_rng(0), 40, 500)
    fitted = NoiseModel.fit(list(x))
    assert fitted.sigma_mps == pytest.approx(truth.sigma_mps, rel=0.05)
    assert fitted.lag_correlations == pytest.approx(truth.lag_correlations, abs=0.03)
    assert (fitted.phi1, fitted.phi2) == pytest.approx((0.28, 0.18), abs=0.04)


def test_published_folder_loads_with_labels_and_the_published_window(tmp_path):
    make_folder(tmp_path / "logs", "toy_cube_0.512_felt_soft", mass="0.512", mu="0.3876", runs=4)
    make_folder(tmp_path / "logs", "toy_cube_1.2_felt_soft", mass="1.2", mu="0.31", runs=3, seed0=10)
    conditions = load_conditions([tmp_path / "logs"])  # a folder of condition folders
    assert [(c.name, c.mass_kg, c.mu, c.n_pushes) for c in conditions] == [
        ("toy_cube_0.512_felt_soft", 0.512, 0.3876, 4), ("toy_cube_1.2_felt_soft", 1.2, 0.31, 3)]
    for c in conditions:
        for p in c.pushes:
            assert p.whole_push and cut_trace(p.velocity_mps, RULE).start == p.reference_start


# -- bad input: one line, exit 2 ------------------------------------------------------------------------
def _cli_error(capsys, *argv) -> str:
    assert data_main(["calibrate", *map(str, argv)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err
    return err


def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys):
    folder, _ = make_folder(tmp_path / "a", "toy_cube_0.512_felt_soft", runs=2)
    (folder / "ground_truth.csv").unlink()
    assert "missing ground_truth.csv" in _cli_error(capsys, folder)
    folder, _ = make_folder(tmp_path / "b", "toy_cube_0.512_felt_soft", runs=2)
    write_ground_truth(folder, "0.512", "None")
    assert "MU_GT is None" in _cli_error(capsys, folder)
    recording = import_folder(folder, tmp_path / "rec").out  # the same pushes as our own recording
    assert "push 1 has no μ label" in _cli_error(capsys, recording)
    good, _ = make_folder(tmp_path / "c", "toy_cube_0.512_felt_soft", runs=2)
    bad = tmp_path / "bad.toml"
    bad.write_text("format = 'phypush-robot-profile/1'\nname = 'x'\n")
    assert "bad.toml" in _cli_error(capsys, good, "--profile", bad)
    assert "cannot read" in _cli_error(capsys, good, "--profile", tmp_path / "missing.toml")
    assert "--fit needs --out" in _cli_error(capsys, good, "--fit")
    assert "unknown profile parameter 'joint_stiction'" in _cli_error(capsys, good, "--fit", "--out",
                                                                      tmp_path / "p.toml", "--params",
                                                                      "joint_stiction")
    assert "no such file or folder" in _cli_error(capsys, tmp_path / "nowhere")
    assert "is not a folder" in _cli_error(capsys, good, "--out", tmp_path / "no" / "p.toml")  # before any work


# -- the fit recovers a known perturbation --------------------------------------------------------------
CONDITIONS = [("cube_0.45_felt", 0.45, 0.42), ("cube_1.3kg_felt", 1.3, 0.33)]  # a folder; a recording
PUSHES = 5


def _perturbed(profile):
    armature = profile.get("joint_armature_kgm2") * TRUE_ARMATURE_FACTOR
    friction = profile.get("joint_frictionloss_nm")
    friction[2] *= TRUE_FRICTION_FACTOR
    return profile.replace(joint_armature_kgm2=armature, joint_frictionloss_nm=friction)


def _real_like_pushes(profile, mass, mu, seed):
    """Simulated pushes at random contact phases, long enough for the published 100-sample context,
    with AR(2) sensor noise: (velocity, ee samples) per push."""
    from phypush_data.sim.push import PushConfig, PushParams, simulate_pushes

    rng = np.random.default_rng(seed)
    config = PushConfig(profile=profile, mass_range_kg=(mass, mass), mu_range=(mu, mu), duration_s=1.4)
    step_m = config.actual_speed_mps * 0.01
    params = [PushParams(push_id=k + 1, mass_kg=mass, mu=mu, cube_offset_m=float(rng.uniform(0, step_m)))
              for k in range(PUSHES)]
    noise = NoiseModel(0.4e-3, 0.28, 0.18).sample(rng, PUSHES, config.n_samples)
    out = []
    for push, e in zip(simulate_pushes(config, params, nthread=1), noise):
        assert push.ok
        lin = push.ee.linear_velocity_mps.copy()
        lin[:, 1] += e
        out.append((push, dataclasses.replace(push.ee, linear_velocity_mps=lin)))
    return out


def _write_published(root: Path, name: str, mass: float, mu: float, pushes) -> None:
    folder = root / name
    folder.mkdir(parents=True)
    write_ground_truth(folder, f"{mass}", f"{mu}")
    for k, (push, ee) in enumerate(pushes, start=1):
        v = ee.linear_velocity_mps[:, 1]
        a = np.concatenate([[v[0]], np.diff(v)]) / 0.01
        loc = locate_window(v)
        run = Run(k, f"20250101-12{k:02d}00", v, a, loc.contact_index, loc.start, loc.start - 20)
        write_run(folder, run, object_id=name.rsplit("_", 2)[0], surface="felt", full=(k == 1))


def _write_recording(path: Path, mass: float, mu: float, pushes) -> None:
    session = SessionInfo(robot_model="franka_panda", controller="test", sample_rate_hz=100.0, source=Source.REAL)
    labels = Labels(mass, MassSource.SCALE, mu, MuSource.INCLINE)
    with Recorder(path, session, tf_stride=0) as rec:
        for push, ee in pushes:
            header = dataclasses.replace(push.header, object_id="cube", surface_id="felt", labels=labels, seed=None)
            with rec.push(header, t_start_ns=push.t_start_ns) as w:
                w.add_ee(ee)


@pytest.fixture(scope="module")
def real_like(tmp_path_factory):
    root = tmp_path_factory.mktemp("real_like")
    truth = _perturbed(START)
    (name0, m0, mu0), (name1, m1, mu1) = CONDITIONS
    _write_published(root / "published", name0, m0, mu0, _real_like_pushes(truth, m0, mu0, seed=1))
    _write_recording(root / "own.mcap", m1, mu1, _real_like_pushes(truth, m1, mu1, seed=2))
    return root


def test_fit_recovers_a_known_perturbation(real_like, tmp_path, capsys):
    out, report = tmp_path / "fitted.toml", tmp_path / "report"
    argv = ["calibrate", str(real_like / "published" / CONDITIONS[0][0]), str(real_like / "own.mcap"), "--fit",
            "--params", "joint_armature_kgm2,joint_frictionloss_nm[2]", "--phases", "4", "--max-evals", "45",
            "--threads", "2", "--profile", str(START_PATH), "--out", str(out), "--report", str(report), "--json"]
    assert data_main(argv) == 0
    d = json.loads(capsys.readouterr().out)
    start = START
    fitted = load_profile(out)
    armature = fitted.get("joint_armature_kgm2") / start.get("joint_armature_kgm2")
    friction = fitted.get("joint_frictionloss_nm")[2] / start.get("joint_frictionloss_nm")[2]
    assert armature == pytest.approx(TRUE_ARMATURE_FACTOR, rel=0.10)
    assert friction == pytest.approx(TRUE_FRICTION_FACTOR, rel=0.10)
    # the fit is much closer than the start, on both conditions
    assert d["fit"]["cost_mm2"] < 0.3 * d["fit"]["start_cost_mm2"]
    assert [c["n_real"] for c in d["start"]["conditions"]] == [PUSHES, PUSHES]
    # the noise model is fitted and written into the profile (from the short steady parts of
    # these 1.4 s pushes: detrending so few samples takes some of the noise with it)
    assert fitted.get("noise_sigma_mps") == pytest.approx(0.4e-3, rel=0.4)
    # provenance, and leave-one-condition-out scores (each condition fitted on the other one)
    f = fitted.fitted_on
    assert f["conditions"] == [c[0] for c in CONDITIONS] and f["pushes"] == {c[0]: PUSHES for c in CONDITIONS}
    assert f["labels"][CONDITIONS[1][0]] == {"mass_kg": 1.3, "mu": 0.33, "speed_mps": 0.08}
    assert f["parameters"][:2] == ["joint_armature_kgm2", "joint_frictionloss_nm[2]"] and "tool" in f
    assert set(f["leave_one_out_rmse_mm_s"]) == {c[0] for c in CONDITIONS}
    assert [h["held_out"] for h in d["leave_one_out"]["conditions"]] == [c[0] for c in CONDITIONS]
    assert (report / "report.json").is_file() and (report / "calibration.png").stat().st_size > 10_000
    # deterministic: the same inputs give the same profile, byte for byte
    again = tmp_path / "again.toml"
    argv[argv.index(str(out))] = str(again)
    argv.remove("--report"), argv.remove(str(report))
    argv[argv.index("--threads") + 1] = "1"
    assert data_main(argv + ["--no-loo"]) == 0
    capsys.readouterr()
    assert load_profile(again).values == fitted.values


def test_the_scans_run_from_the_command_line(real_like, tmp_path, capsys):
    """--scan-mu and --read-traces on the real-like conditions (made at the perturbed profile and
    scored at the start one): the text and the report carry one line / entry per condition."""
    argv = ["calibrate", str(real_like / "published" / CONDITIONS[0][0]), str(real_like / "own.mcap"),
            "--scan-mu", "--read-traces", "--phases", "1", "--threads", "2", "--profile", str(START_PATH),
            "--report", str(tmp_path / "report")]
    assert data_main(argv) == 0
    text = capsys.readouterr().out
    assert "best μ at the labelled mass" in text and "what the simulator reads" in text
    d = json.loads((tmp_path / "report" / "report.json").read_text())
    assert [b["condition"] for b in d["best_mu"]] == [c[0] for c in CONDITIONS]
    for b, r, (_, mass, mu) in zip(d["best_mu"], d["simulator_reading"], CONDITIONS):
        assert b["mu_label"] == mu and b["rmse_best_mm_s"] <= b["rmse_label_mm_s"]
        assert r["mass_label_kg"] == mass and r["rmse_mm_s"] <= b["rmse_best_mm_s"] + 1e-9  # 2-D ⊇ 1-D
