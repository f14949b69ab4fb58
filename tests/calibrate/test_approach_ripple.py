"""noise.approach_ripple: the steady approach split into what every push shares and what each adds."""
from __future__ import annotations

import numpy as np
import pytest

from factories import load_benchmark
from phypush_data.calibrate.conditions import RealPush
from phypush_data.calibrate.noise import MIN_RIPPLE_PUSHES, approach_ripple

N_SAMPLES, WINDOW_START = 420, 360


def _pushes(n: int, ripple_rms_mps: float, sigma_mps: float, seed: int = 0, whole: bool = True):
    rng = np.random.default_rng(seed)
    t = np.arange(N_SAMPLES) * 0.01
    # a ripple of two incommensurate lines, as a gear ripple along the path would be
    shape = np.sin(2 * np.pi * 3.4 * t + 0.3) + 0.6 * np.sin(2 * np.pi * 7.1 * t + 1.9)
    ripple = ripple_rms_mps * shape / np.sqrt(np.mean(shape ** 2))
    drift = rng.normal(0, 1e-3, size=(n, 1)) * t  # a per-push slow drift: detrended away
    v = 0.08 + ripple + drift + rng.normal(0, sigma_mps, size=(n, N_SAMPLES))
    return [(RealPush(k, v[k], whole, None), WINDOW_START) for k in range(n)]


def test_a_shared_ripple_and_white_noise_are_told_apart():
    r = approach_ripple(_pushes(24, ripple_rms_mps=1.4e-3, sigma_mps=1.7e-3))
    assert r.n_pushes == 24 and r.n_samples == WINDOW_START - 10 - 150
    assert r.common_rms_mps == pytest.approx(1.4e-3, rel=0.08)
    assert r.residual_sigma_mps == pytest.approx(1.7e-3, rel=0.04)
    assert abs(r.residual_lag1) < 0.05  # the residual is white: the ripple went into the common part
    assert r.split_half_correlation > 0.85
    d = r.to_dict()
    assert d["common_rms_mm_s"] == pytest.approx(1.4, rel=0.08) and d["pushes"] == 24


def test_without_a_shared_ripple_the_common_part_is_only_its_noise_taken_out():
    r = approach_ripple(_pushes(24, ripple_rms_mps=0.0, sigma_mps=1.7e-3, seed=3))
    # the mean of 24 pushes still carries σ/√24 ≈ 0.35 mm/s of noise; that is removed
    assert r.common_rms_mps < 0.15e-3
    assert abs(r.split_half_correlation) < 0.2
    assert r.residual_sigma_mps == pytest.approx(1.7e-3, rel=0.04)


def test_too_few_whole_pushes_give_no_split():
    assert approach_ripple(_pushes(MIN_RIPPLE_PUSHES - 1, 1e-3, 1e-3)) is None
    assert approach_ripple(_pushes(8, 1e-3, 1e-3, whole=False)) is None  # cut-out contexts only
    assert approach_ripple([(p, 170) for p, _ in _pushes(8, 1e-3, 1e-3)]) is None  # no steady part


# -- benchmarks/approach_ripple.py ------------------------------------------------------------------
def _benchmark():
    return load_benchmark("approach_ripple")


def test_the_extrapolation_check_carries_a_steady_line_and_not_a_chirp():
    bench = _benchmark()
    t = np.arange(300) * 0.01
    steady = bench.extrapolation(1.5 * np.sin(2 * np.pi * 3.4 * t + 0.4), 1)[0]
    assert steady["freqs_hz"] == [pytest.approx(3.4, abs=0.05)] and steady["r2_held_out"] > 0.98
    # a line whose frequency drifts (as a joint's speed changes along the path) does not carry over
    chirp = bench.extrapolation(1.5 * np.sin(2 * np.pi * (2.0 * t + 0.6 * t ** 2)), 1)[0]
    assert chirp["r2_held_out"] < 0.3


def test_the_residual_spans_tell_a_shared_error_from_separate_ones():
    from phypush_data.calibrate.traces import TraceRule

    bench, rule = _benchmark(), TraceRule()
    rng = np.random.default_rng(1)
    shared = np.sin(np.arange(rule.length) / 3.0)
    conditions = []
    for k in range(4):
        real = 80 + shared + 0.1 * rng.normal(size=rule.length)
        real[rule.window.start:] += rng.normal(0, 1.0, size=rule.length - rule.window.start)  # own errors
        conditions.append({"condition": f"c{k}", "traces_mm_s": {"real_mean": real.tolist(),
                                                                 "sim": np.full(rule.length, 80.0).tolist()}})
    spans = bench.residual_spans(conditions, rule)
    assert spans["lead"]["mean_pairwise_correlation"] > 0.9
    assert spans["lead"]["common_rms_mm_s"] == pytest.approx(np.sqrt(np.mean(shared[:rule.window.start] ** 2)), rel=0.1)
    assert spans["dip"]["mean_pairwise_correlation"] < spans["lead"]["mean_pairwise_correlation"] - 0.3
    assert set(spans["dip"]["rms_mm_s"]) == {"c0", "c1", "c2", "c3"}


# -- label_scan: the μ the simulator needs at a condition's mass --------------------------------------
def test_the_mu_scan_finds_the_mu_that_made_the_trace_not_the_label(tmp_path):
    from phypush_data.calibrate import CalibrationOptions, Condition, PreparedCondition
    from phypush_data.calibrate.label_scan import best_mu
    from phypush_data.calibrate.simulation import SimRequest, simulate_traces
    from phypush_data.robot import default_profile

    profile, options = default_profile(), CalibrationOptions(phases=2, nthread=2)
    cases = [("light", 0.6, 0.31, 0.40), ("heavy", 1.4, 0.52, 0.45)]  # name, mass, true μ, label
    truth = simulate_traces(profile, [SimRequest(m, mu, 0.08) for _, m, mu, _ in cases], phases=2, nthread=2)
    prepared = [PreparedCondition(Condition(name, "cube", "felt", m, label, 0.08, (0.15,) * 3, "test", ()),
                                  t.traces_mps, (), (), (0, 0))
                for (name, m, _, label), t in zip(cases, truth)]
    found = best_mu(profile, prepared, options)
    assert [b.condition for b in found] == ["light", "heavy"]
    for b, (_, _, mu, label) in zip(found, cases):
        assert b.mu_best == pytest.approx(mu, abs=1e-9)  # on the 0.01 grid: exactly the μ simulated
        assert b.rmse_best_mps < 1e-9 < 1e-4 < b.rmse_label_mps and b.mu_label == label
        assert b.to_dict()["mu_best_minus_label"] == pytest.approx(mu - label)
    # its trace is the simulated one at that μ, drawn into the calibration figure
    np.testing.assert_allclose(found[0].trace_mps, truth[0].traces_mps.mean(axis=0), atol=1e-12)
    assert "trace_mm_s" not in found[0].to_dict(traces=False)
    from phypush_data.calibrate import compare_condition
    from phypush_data.calibrate.figure import draw

    reports = [compare_condition(p.condition.name, p.condition.mass_kg, p.condition.mu, p.traces_mps,
                                 {"nominal": p.traces_mps}) for p in prepared]
    png = draw(reports, tmp_path / "c.png", best_mu=found)
    assert png.stat().st_size > 10_000


def test_the_simulators_own_reading_recovers_the_mass_and_mu_that_made_a_trace():
    from phypush_data.calibrate import CalibrationOptions, Condition, PreparedCondition
    from phypush_data.calibrate.label_scan import simulator_reading
    from phypush_data.calibrate.simulation import SimRequest, simulate_traces
    from phypush_data.robot import default_profile

    profile, options = default_profile(), CalibrationOptions(phases=1, nthread=2)
    label_kg, true_kg, true_mu = 1.0, 0.87, 0.33  # read 13 % light: on the fine grid, off the coarse one
    (truth,) = simulate_traces(profile, [SimRequest(true_kg, true_mu, 0.08)], phases=1, nthread=2)
    prepared = [PreparedCondition(Condition("c", "cube", "felt", label_kg, 0.45, 0.08, (0.15,) * 3, "test", ()),
                                  truth.traces_mps, (), (), (0, 0))]
    (r,) = simulator_reading(profile, prepared, options)
    assert r.mass_kg == pytest.approx(true_kg, abs=1e-9) and r.mu == pytest.approx(true_mu, abs=1e-9)
    assert r.rmse_mps < 1e-9 and not r.at_edge
    d = r.to_dict()
    assert d["mass_error_pct"] == pytest.approx(-13.0) and d["mu_error"] == pytest.approx(0.33 - 0.45)
