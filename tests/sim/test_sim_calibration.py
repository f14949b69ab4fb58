"""Sim-to-real: the default Panda scene reproduces the real contact dip and its half-recovery time
within ±20 % for the three real conditions (benchmarks/calibration.py), and the figure functions
behave on synthetic traces. The real logs are read where they lie; without them the comparison
is skipped."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from phypush_data.sim import calibration as cal

REPO = Path(__file__).resolve().parents[2]
REAL = REPO.parent / "shared" / "real-franka"


@pytest.mark.skipif(not (REAL / "calibration").is_dir(), reason="real Franka logs (../shared/real-franka) absent")
def test_simulated_dip_and_recovery_match_the_real_robot():
    result = subprocess.run([sys.executable, str(REPO / "benchmarks" / "calibration.py"), "--real-dir", str(REAL)],
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert len(report["conditions"]) == 3
    for c in report["conditions"]:
        assert c["n_real"] == 10 and not c["sim_failed"]
        assert c["real_window_rule_matches_log"] == 10  # our window rule is the pipeline's
        for figure, ratio in c["ratio_sim_over_real"].items():
            assert 0.8 <= ratio <= 1.2, f"{c['condition']}: {figure} sim/real = {ratio:.3f}"
    noise = report["noise_model"]
    assert 1.5 < noise["sigma_mm_s"] < 3.0 and 0.2 < noise["lag1"] < 0.5


def test_figures_of_a_synthetic_dip():
    v = np.full(200, 0.08)
    v[100:110] = 0.07  # a 10 mm/s dip for 10 samples, then back
    start = cal.window_start(v, 60, 160)
    assert start == 100 - 3
    figures = cal.dip_figures(v, start)
    assert figures.v_before_mps == pytest.approx(0.08)
    assert figures.dip_mps == pytest.approx(0.01)
    # the 3-sample mean first reaches its minimum at 102 and is back above half the dip at 111
    assert figures.half_recovery_s == pytest.approx(0.09)


def test_noise_model_fit_recovers_its_parameters():
    truth = cal.NoiseModel(2.2e-3, 0.28, 0.18)
    x = truth.sample(np.random.default_rng(0), 40, 500)
    fitted = cal.NoiseModel.fit(list(x))
    assert fitted.sigma_mps == pytest.approx(truth.sigma_mps, rel=0.05)
    assert fitted.lag_correlations == pytest.approx(truth.lag_correlations, abs=0.03)
