"""Metrics: fixed-range NRMSE, (std), bias, OOD mean, R², per-mass-bin errors."""
from __future__ import annotations

import math

import numpy as np
import pytest

from phypush_model import metrics


def test_nrmse_uses_fixed_global_ranges():
    pred, true = np.array([1.0, 2.0]), np.array([1.28, 2.0])
    assert metrics.nrmse(pred, true, 2.8) == pytest.approx(math.sqrt(0.28 ** 2 / 2) / 2.8)
    cell = metrics.scores(pred, np.array([0.3, 0.3]), true, np.array([0.355, 0.3]))
    assert cell["nrmse_mass"] == pytest.approx(math.sqrt(0.28 ** 2 / 2) / 2.8)
    assert cell["nrmse_mu"] == pytest.approx(math.sqrt(0.055 ** 2 / 2) / 0.55)
    assert cell["n"] == 2


def test_std_and_bias():
    pred, true = np.array([1.0, 3.0, 2.0]), np.array([2.0, 2.0, 2.0])
    assert metrics.nrmse_std(pred, true, 2.0) == pytest.approx(np.std([1.0, 1.0, 0.0]) / 2.0)
    assert metrics.bias(pred, true) == pytest.approx(0.0)
    assert metrics.bias(pred + 0.5, true) == pytest.approx(0.5)


def test_nan_predictions_are_left_out():
    pred, true = np.array([np.nan, np.nan]), np.array([1.0, 2.0])
    assert math.isnan(metrics.nrmse(pred, true, 2.8))
    assert metrics.nrmse(np.array([np.nan, 2.0]), true, 1.0) == 0.0


def test_training_max_reference_on_ood_mass():
    # facts.md: predicting 2.0 kg for m ~ U(2, 3] scores ~0.206 with the 2.8 kg range
    m = np.linspace(2.0, 3.0, 100_001)
    assert metrics.nrmse(np.full_like(m, 2.0), m, 2.8) == pytest.approx(0.206, abs=1e-3)


def test_mean_cell_is_plain_mean_and_sums_n():
    cells = [{"nrmse_mass": 0.1, "n": 10}, {"nrmse_mass": 0.2, "n": 5}, {"nrmse_mass": 0.6, "n": 1}]
    out = metrics.mean_cell(cells)
    assert out["nrmse_mass"] == pytest.approx(0.3) and out["n"] == 16
    assert math.isnan(metrics.mean_cell([{"x": 1.0}, {"x": float("nan")}])["x"])


def test_r2():
    obs = np.array([1.0, 2.0, 3.0, 4.0])
    assert metrics.r2(obs, obs) == pytest.approx(1.0)
    assert metrics.r2(obs, np.full(4, obs.mean())) == pytest.approx(0.0)
    assert metrics.r2(obs, obs + 1.0) == pytest.approx(1 - 4 / 5)


def test_physics_r2_is_one_for_true_parameters(synthetic_dataset):
    from phypush_model.data import load_windows

    ws = load_windows(synthetic_dataset)
    m, mu = ws.labels()
    r = metrics.physics_r2(m, mu, ws.signal("a_obj_mps2"), ws.signal("f_net_n"), ws.signal("f_fric_n"))
    assert r["newton"] == pytest.approx(1.0, abs=1e-6)  # F_net = m a exactly per 10 ms bin
    assert r["coulomb"] > 0.95  # normal force a little above m g while pushed


def test_mass_bins():
    m = np.array([0.25, 0.3, 1.1, 2.95])
    rows = metrics.mass_bin_errors(m + np.array([0.1, -0.1, 0.2, 0.0]), np.full(4, 0.3), m, np.full(4, 0.3))
    assert len(rows) == 14 and rows[0]["mass_lo_kg"] == pytest.approx(0.2)
    assert rows[0]["n"] == 2 and rows[0]["rmse_mass"] == pytest.approx(0.1) and rows[0]["bias_mass"] == pytest.approx(0)
    assert rows[4]["n"] == 1 and rows[4]["rmse_mass"] == pytest.approx(0.2)
    assert rows[-1]["n"] == 1 and rows[-1]["rmse_mass"] == pytest.approx(0.0)
    assert rows[1]["n"] == 0 and math.isnan(rows[1]["rmse_mass"])
