"""Baselines: MORRF features and forests, the analytic controller model, trivial references."""
from __future__ import annotations

import numpy as np
import pytest

from phypush_model.baselines.analytic import (AnalyticBaseline, ControllerParams, contact_force,
                                              estimate_mass_mu, fit_controller, identify_free_push)
from phypush_model.baselines.morrf import MorrfBaseline, morrf_features, segment_features
from phypush_model.baselines.trivial import ClippedRangeBaseline, MeanBaseline
from phypush_model.data import load_windows
from phypush_model.metrics import scores


@pytest.fixture(scope="module")
def windows(synthetic_dataset):
    ws = load_windows(synthetic_dataset)
    return ws, ws.where((ws.domain == "seen") & (ws.split == "train"))


def test_segment_features_by_hand():
    x = np.concatenate([np.full(20, 1.0), np.tile([0.0, 2.0], 10), np.full(20, -3.0)])[None, :]
    f = segment_features(x)
    # per segment: mean, population std, rms
    np.testing.assert_allclose(f[0], [1, 0, 1, 1, 1, np.sqrt(2), -3, 0, 3])


def test_morrf_has_27_features():
    rng = np.random.default_rng(0)
    assert morrf_features(*(rng.normal(size=(5, 60)) for _ in range(3))).shape == (5, 27)


def test_morrf_fits_in_domain_but_cannot_extrapolate(windows):
    ws, train = windows
    est = MorrfBaseline(n_estimators=20).fit(train)
    pm, pmu = est.predict(ws)
    m, mu = ws.labels()
    test = (ws.domain == "seen") & (ws.split == "test")
    cell = scores(pm[test], pmu[test], m[test], mu[test])
    assert cell["nrmse_mass"] < 0.06 and cell["nrmse_mu"] < 0.1
    assert pm.max() <= m[(ws.domain == "seen") & (ws.split == "train")].max() + 1e-9  # no extrapolation
    assert "privileged" in est.input_kind


def test_trivial_references(windows):
    ws, train = windows
    m_tr, mu_tr = train.labels()
    pm, pmu = MeanBaseline().fit(train).predict(ws)
    assert np.allclose(pm, m_tr.mean()) and np.allclose(pmu, mu_tr.mean())
    pm, pmu = ClippedRangeBaseline().fit(train).predict(ws)
    m, mu = ws.labels()
    assert np.allclose(pm, np.clip(m, m_tr.min(), m_tr.max()))
    assert pm.max() <= m_tr.max() and pmu.max() <= mu_tr.max()


def test_fit_controller_identifies_the_pusher(windows, pusher_params):
    _, train = windows
    m, mu = train.labels()
    p = fit_controller(train.signal("velocity_mps"), m, mu)
    true = pusher_params
    assert p.kp_npm == pytest.approx(true.kp_npm, rel=0.1)
    assert p.kd_nspm == pytest.approx(true.kd_nspm, rel=0.15)
    assert p.m_eff_kg == pytest.approx(true.m_eff_kg, rel=0.15)
    assert 2.0 <= p.contact_time_samples <= 3.0  # contact inside the sample period before T_min


def test_contact_force_matches_the_recorded_push_force(windows, pusher_params):
    ws, _ = windows
    true = pusher_params
    p = ControllerParams(m_eff_kg=true.m_eff_kg, kp_npm=true.kp_npm, kd_nspm=true.kd_nspm)
    force, _ = contact_force(ws.signal("velocity_mps"), p)
    recorded = ws.signal("f_push_n")
    steady = slice(30, None)  # away from the impact, the bin-average estimate is close
    err = np.abs(force[:, steady] - recorded[:, steady]).mean() / np.abs(recorded[:, steady]).mean()
    assert err < 0.05


def test_analytic_baseline_estimates_and_extrapolates(windows):
    ws, train = windows
    est = AnalyticBaseline().fit(train)
    pm, pmu = est.predict(ws)
    m, mu = ws.labels()
    seen = ws.domain == "seen"
    cell = scores(pm[seen], pmu[seen], m[seen], mu[seen])
    assert cell["nrmse_mass"] < 0.08 and cell["nrmse_mu"] < 0.12, cell
    heavy = ws.domain == "ood_m"
    cell = scores(pm[heavy], pmu[heavy], m[heavy], mu[heavy])
    assert cell["nrmse_mass"] < 0.3 and cell["nrmse_mu"] < 0.2, cell
    assert pm[heavy].mean() > 2.0  # a physical model is not bounded by the training labels


def test_analytic_with_known_parameters_needs_no_fit(windows, pusher_params):
    ws, _ = windows
    true = pusher_params
    p = ControllerParams(m_eff_kg=true.m_eff_kg, kp_npm=true.kp_npm, kd_nspm=true.kd_nspm,
                         contact_time_samples=2.2)
    pm, pmu = AnalyticBaseline(p).fit(ws).predict(ws)
    m, mu = ws.labels()
    seen = ws.domain == "seen"
    assert scores(pm[seen], pmu[seen], m[seen], mu[seen])["nrmse_mass"] < 0.08
    np.testing.assert_allclose(estimate_mass_mu(ws.signal("velocity_mps"), p)[0], pm)


def test_identify_free_push_recovers_gains():
    # simulate a free push from rest: M a = K_p (x_ref - x) - K_d v, 1 ms steps, sampled at 100 Hz
    m_eff, kp, kd, v_cmd, dt = 4.0, 2500.0, 250.0, 0.08, 1e-4
    x = v = x_ref = 0.0
    samples = [0.0]  # the push starts at rest at t = 0
    for step in range(1, 3001):
        x_ref += v_cmd * dt
        v += dt * (kp * (x_ref - x) - kd * v) / m_eff
        x += dt * v
        if step % 100 == 0:
            samples.append(v)
    p = identify_free_push(np.array(samples), v_cmd, m_eff)
    assert p.kp_npm == pytest.approx(kp, rel=0.05) and p.kd_nspm == pytest.approx(kd, rel=0.05)
