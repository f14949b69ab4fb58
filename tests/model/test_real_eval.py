"""Real-world evaluation: per-condition numbers, μ ordering, reference, report files, CLI."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from phypush_cli.model import main
from phypush_model import real_eval

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "real"))
from franka_layout import make_folder  # noqa: E402  (synthetic published layout, no real log copied)

GOLDEN = Path(__file__).resolve().parents[1] / "golden" / "dataset-v1.0"
pytestmark = pytest.mark.skipif(not GOLDEN.is_dir(), reason="golden dataset not present")


def _conditions(keys_labels: list[tuple[str, float, float, int]]) -> pl.DataFrame:
    rows = [{"object": k, "surface": "s", "mass_kg": m, "mu": mu, "key": k}
            for k, m, mu, n in keys_labels for _ in range(n)]
    return pl.DataFrame(rows)


def test_condition_table_means_errors_and_friction_force():
    cond = _conditions([("a", 0.5, 0.4, 2), ("b", 1.0, 0.3, 3)])
    pred_m = np.array([0.4, 0.6, 1.1, 1.2, 1.3])
    pred_mu = np.array([0.5, 0.3, 0.2, 0.3, 0.4])
    rows = real_eval.condition_table(pred_m, pred_mu, cond)
    a, b = rows
    assert (a["key"], a["n"], b["n"]) == ("a", 2, 3)
    assert a["mass_kg_mean"] == pytest.approx(0.5) and a["mass_error_pct"] == pytest.approx(0.0, abs=1e-9)
    assert b["mass_kg_mean"] == pytest.approx(1.2) and b["mass_error_pct"] == pytest.approx(20.0)
    assert b["mass_kg_std"] == pytest.approx(0.1)  # sample std over the condition's pushes
    assert a["mu_error"] == pytest.approx(0.0, abs=1e-12)
    assert b["f_fric_n"] == pytest.approx(0.3 * 1.0 * 9.81)
    assert b["f_fric_n_mean"] == pytest.approx(np.mean(pred_mu[2:] * pred_m[2:] * 9.81))


def test_mu_correlation_and_order():
    rows = [{"mu": mu, "mu_mean": est} for mu, est in ((0.25, 0.30), (0.34, 0.35), (0.43, 0.41))]
    c = real_eval.mu_correlation(rows)
    assert c["same_order"] and c["pairs_in_order"] == 3 and c["spearman"] == pytest.approx(1.0)
    rows[0]["mu_mean"] = 0.45  # the lowest μ now read highest
    c = real_eval.mu_correlation(rows)
    assert not c["same_order"] and c["pairs_in_order"] == 1 and c["spearman"] < 0


def test_constant_mu_reference_is_the_mean_over_conditions():
    rows = [{"mu": 0.2}, {"mu": 0.4}]
    mu = np.array([0.2, 0.2, 0.2, 0.4])  # more pushes of one condition do not move the constant
    ref = real_eval.constant_mu_reference(np.ones(4), mu, rows)
    assert ref["mu"] == pytest.approx(0.3)
    assert ref["nrmse_mu"] == pytest.approx(0.1 / 0.55)
    assert ref["nrmse_mu_real_range"] == pytest.approx(0.1 / 0.3046)


def test_evaluate_real_on_published_layout_folders(tmp_path, capsys):
    real = tmp_path / "real"
    for i, (name, mass, mu) in enumerate((("cube_0.498_rubber", "0.498", "0.4334"),
                                          ("cube_0.798_wood_rough", "0.798", "0.255"),
                                          ("cube_1.456_wood_smooth", "1.456", "0.3421"))):
        make_folder(real, name, mass=mass, mu=mu, runs=3, seed0=10 * i)
    run = tmp_path / "run"
    assert main(["train", "--dataset", str(GOLDEN), "--loss", "data", "--recipe", "fast", "--epochs", "1",
                 "--out", str(run), "--no-progress"]) == 0
    out = tmp_path / "report"
    capsys.readouterr()
    assert main(["evaluate", "--real", str(real), "--run", str(run), "--out", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    (model,) = report["models"].values()
    assert [c["n"] for c in model["conditions"]] == [3, 3, 3]
    assert sorted(c["mass_kg"] for c in report["conditions"]) == [0.498, 0.798, 1.456]
    assert model["mu_correlation"]["pairs"] == 3
    assert 0 < model["pooled"]["nrmse_mass"] < 2 and model["pooled"]["n"] == 9
    assert report["constant_mu"]["mu"] == pytest.approx((0.4334 + 0.255 + 0.3421) / 3)
    for name in ("report_real.json", "report_real.md", "real-radar.png"):
        assert (out / name).is_file()
    assert "Constant-μ reference" in (out / "report_real.md").read_text()


def test_evaluate_real_on_a_dataset_and_argument_errors(tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["train", "--dataset", str(GOLDEN), "--loss", "data", "--recipe", "fast", "--epochs", "1",
                 "--out", str(run), "--no-progress"]) == 0
    capsys.readouterr()
    assert main(["evaluate", "--real", str(GOLDEN), "--run", str(run), "--out", str(tmp_path / "r"),
                 "--no-plots", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert [c["n"] for c in report["conditions"]] == [2]  # the golden dataset's two real pushes
    assert main(["evaluate", "--run", str(run), "--out", str(tmp_path / "r")]) == 2
    assert "--dataset" in capsys.readouterr().err
