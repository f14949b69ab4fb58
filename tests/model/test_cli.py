"""phypush-model: train / evaluate / estimate end to end on a dataset folder; errors; help."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from phypush_cli.model import main

GOLDEN = Path(__file__).resolve().parents[1] / "golden" / "dataset-v1.0"
pytestmark = pytest.mark.skipif(not GOLDEN.is_dir(), reason="golden dataset not present")


@pytest.mark.parametrize("command", ["train", "evaluate", "estimate"])
def test_help_has_examples(command, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main([command, "--help"])
    assert exit_info.value.code == 0
    assert "examples:" in capsys.readouterr().out


def test_train_evaluate_estimate(tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["train", "--dataset", str(GOLDEN), "--loss", "force", "--recipe", "fast", "--epochs", "1",
                 "--out", str(run), "--no-progress", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["finished"] and (run / "best.pt").is_file()

    report = tmp_path / "report"
    assert main(["evaluate", "--dataset", str(GOLDEN), "--run", str(run), "--baseline", "mean",
                 "--out", str(report), "--no-plots", "--json"]) == 0
    models = json.loads(capsys.readouterr().out)
    assert set(models) == {"run", "mean"} and "test" in models["run"]
    assert (report / "report.md").is_file()

    assert main(["estimate", "--run", str(run), str(GOLDEN), "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert len(rows) == 8 and {"episode_id", "mass_kg", "mu", "true_mass_kg"} <= set(rows[0])

    window = tmp_path / "window.npy"
    np.save(window, np.full(60, 0.08))
    assert main(["estimate", "--run", str(run), str(window)]) == 0
    assert "mass" in capsys.readouterr().out


def test_errors_are_one_line_and_exit_2(tmp_path, capsys):
    assert main(["train", "--dataset", str(tmp_path / "nope"), "--loss", "data", "--out", str(tmp_path / "r"),
                 "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("phypush-model: error: ") and "\n" not in err
    assert main(["estimate", "--run", str(tmp_path / "missing"), str(GOLDEN)]) == 2
    assert capsys.readouterr().err.startswith("phypush-model: error: ")


def test_estimate_on_a_recording(tmp_path, capsys):
    synthetic = pytest.importorskip("phypush_data.convert.synthetic")
    recording = synthetic.write_recording(tmp_path / "pushes.mcap", range(3), seed=1)
    run = tmp_path / "run"
    assert main(["train", "--dataset", str(GOLDEN), "--loss", "data", "--recipe", "fast", "--epochs", "1",
                 "--out", str(run), "--no-progress"]) == 0
    capsys.readouterr()
    assert main(["estimate", "--run", str(run), str(recording), "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["push_id"] for r in rows] == [0, 1, 2]
    assert all(r["mass_kg"] > 0 and 0 < r["mu"] < 1 for r in rows)
    from phypush_data.window import locate_window

    _, ee, _, _ = synthetic.push(0, seed=1)
    assert rows[0]["window_start"] == locate_window(ee.linear_velocity_mps[:, 1]).start  # converter's rule
