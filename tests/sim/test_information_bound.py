"""benchmarks/information_bound.py: its covariance, its bound and its Jacobian are what they claim."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from factories import load_benchmark
from phypush_data.calibrate.noise import NoiseModel
from phypush_data.robot.profile import default_profile
from phypush_data.robot.randomization import load_randomization

REPO = Path(__file__).resolve().parents[2]
ib = load_benchmark("information_bound")


def test_ar2_covariance_is_the_noise_models_own():
    model = NoiseModel(sigma_mps=0.002, phi1=0.28, phi2=0.18)
    x = model.sample(np.random.default_rng(0), 20000, 12)
    empirical = np.cov(x, rowvar=False)
    expected = ib.ar2_covariance(0.002, 0.28, 0.18, 12)
    assert np.allclose(empirical, expected, atol=0.04 * 0.002 ** 2)


def test_crb_is_the_variance_of_the_best_unbiased_estimator():
    # a linear trace y = J θ + AR(2) noise: generalised least squares is efficient, so its error
    # covariance over many noise draws is the bound
    rng = np.random.default_rng(1)
    T = 40
    J = np.stack([np.exp(-np.arange(T) / 8.0), np.linspace(0, 1, T), np.sin(np.arange(T) / 5.0)], axis=1)
    sigma = ib.ar2_covariance(0.002, 0.3, 0.2, T)
    sinv = np.linalg.inv(sigma)
    bound = ib.crb(J, sinv, np.array([1e9]), np.array([True]))  # the third column: a nuisance of no prior
    noise = NoiseModel(0.002, 0.3, 0.2).sample(rng, 8000, T)
    gls = np.linalg.solve(J.T @ sinv @ J, J.T @ sinv)
    err = noise @ gls.T
    assert np.allclose(np.var(err[:, :2], axis=0), np.diag(bound), rtol=0.08)
    # knowing the nuisance can only help, and so can a prior on the labels
    known = ib.crb(J, sinv, np.array([1e9]), np.array([False]))
    prior = ib.crb(J, sinv, np.array([1e9]), np.array([True]), np.array([1e-3, 1e-3]))
    assert np.all(np.diag(known) <= np.diag(bound) + 1e-18) and np.all(np.diag(prior) < np.diag(bound))


def test_expected_bayes_estimate_is_the_linear_gaussian_posterior_mean():
    # at_point's pull toward the prior, θ − C Σ0⁻¹ (θ − θ0), against the posterior mean of a linear
    # trace averaged over noise draws
    rng = np.random.default_rng(2)
    T = 30
    J = np.stack([np.exp(-np.arange(T) / 6.0), 0.3 * np.linspace(0, 1, T)], axis=1)
    sigma = ib.ar2_covariance(0.05, 0.3, 0.2, T)
    sinv = np.linalg.inv(sigma)
    theta0, prior_std, theta = np.array([1.0, 0.3]), np.array([0.5, 0.1]), np.array([0.4, 0.45])
    c = ib.crb(np.concatenate([J, np.zeros((T, 1))], axis=1), sinv, np.array([1.0]), np.array([False]), prior_std)
    expected = theta - c @ ((theta - theta0) / prior_std ** 2)
    s0 = np.diag(prior_std ** 2)
    gain = s0 @ J.T @ np.linalg.inv(J @ s0 @ J.T + sigma)
    y = theta @ J.T + NoiseModel(0.05, 0.3, 0.2).sample(rng, 6000, T)
    posterior_means = theta0 + (y - J @ theta0) @ gain.T
    assert np.allclose(posterior_means.mean(axis=0), expected, atol=0.01)
    assert np.abs(expected - theta).max() > 0.05  # the pull is real at this noise, not a rounding


def test_mass_sensitivity_is_physical_and_contact_aligned():
    profile = default_profile()
    step_m = 0.08 * float(profile.get("speed_scale")) * 0.01
    nuis = ib.nuisances(load_randomization("default"), profile, 0.15, step_m)
    names = [n.name for n in nuis]
    assert "phase" in names and "speed_scale" in names and "noise_sigma_mps" not in names
    J = ib.jacobians(profile, nuis, 1.0, 0.3, 3, 60, 1)
    assert J.shape == (60, 2 + len(nuis))
    # a heavier cube slows the pusher more in the dip; more friction too
    assert J[3:20, 0].min() < 0 and J[3:30, 1].mean() < 0
    # a bigger cube placed to touch at the same time changes the trace far less than its timing would
    edge = J[:, 2 + names.index("cube_edge_m")] * nuis[names.index("cube_edge_m")].std
    phase = J[:, 2 + names.index("phase")] * nuis[names.index("phase")].std
    assert np.sqrt(np.mean(edge ** 2)) < 0.2 * np.sqrt(np.mean(phase ** 2))


def test_script_reports_bounds_that_order_as_they_must():
    result = subprocess.run([sys.executable, str(REPO / "benchmarks" / "information_bound.py"), "--grid", "1", "1",
                             "--threads", "1"], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["cores"] >= 1 and report["mujoco"]
    seen = report["cells"]["seen"]
    assert seen["failed_points"] == 0
    b = seen["pre_contact_3_length_60"]
    for key in ("nrmse_mass", "nrmse_mu"):
        assert 0 < b["noise_only"][key] <= b["noise_and_all_nuisances"][key]
        assert b["noise_and_all_nuisances+label_prior"][key] < b["noise_and_all_nuisances"][key]
    # a faster push hands the cube more momentum against the same noise: a tighter bound
    fast = subprocess.run([sys.executable, str(REPO / "benchmarks" / "information_bound.py"), "--grid", "1", "1",
                           "--threads", "1", "--speed", "0.16"], capture_output=True, text=True, timeout=300)
    assert fast.returncode == 0, fast.stderr
    f = json.loads(fast.stdout)["cells"]["seen"]["pre_contact_3_length_60"]["noise_only"]
    assert f["nrmse_mass"] < 0.7 * b["noise_only"]["nrmse_mass"] and f["nrmse_mu"] < 0.7 * b["noise_only"]["nrmse_mu"]


def test_bad_input_is_one_line_and_exit_2(tmp_path):
    bad = tmp_path / "r.toml"
    bad.write_text("format = 'phypush-randomization/1'\nname = 'x'\n[parameters.speed_scale]\nrange = [1.1, 0.9]\n")
    for extra in (["--randomize", str(bad)], ["--randomize", str(tmp_path / "missing.toml")], ["--speed", "0"]):
        result = subprocess.run([sys.executable, str(REPO / "benchmarks" / "information_bound.py"), "--grid", "1", "1",
                                 *extra], capture_output=True, text=True, timeout=120)
        assert result.returncode == 2 and "Traceback" not in result.stderr, result.stderr
        assert result.stderr.strip().splitlines()[-1].startswith("information_bound.py: error: ")
