"""benchmarks/calibration.py loads, and says so in one JSON line when the real logs are missing."""
from __future__ import annotations

import json

from factories import load_benchmark


def test_missing_real_logs_exit_3_with_a_json_error(tmp_path, capsys):
    bench = load_benchmark("calibration")
    assert bench.main(["--real-dir", str(tmp_path / "nowhere"), "--refit-at-best-mu"]) == 3
    out = json.loads(capsys.readouterr().out)
    assert out["benchmark"] == "calibration" and "nowhere" in out["error"]
    # the bounds rule: conditions under 0.498 kg are reported without a bound
    rows = [{"condition": "a", "mass_kg": 0.39, "rmse_mm_s": 2.0, "ratio_gap_over_mu_sensitivity": 2.0},
            {"condition": "b", "mass_kg": 0.8, "rmse_mm_s": 0.9, "ratio_gap_over_mu_sensitivity": 0.4}]
    bounds = bench._bounds(rows)
    assert bounds["all_met"] and bounds["unbounded"] == ["a"] and [r["condition"] for r in bounds["conditions"]] == ["b"]
