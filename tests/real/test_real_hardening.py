"""Issue 11 (items 8-9) on the real-data side: incline std, `record real --name`, CSV line endings,
progress output off a terminal. The CSV folders are synthetic (franka_layout.py), never copied logs."""
from __future__ import annotations

import json

import numpy as np
import pytest
from franka_layout import make_folder

from phypush_cli.data import main as data_main
from phypush_data.errors import InputError
from phypush_data.real.franka_csv import import_folder
from phypush_data.real.incline import measure
from phypush_data.recording import read_recording

REAL = ["record", "real", "--robot", "sim", "--object", "cube15", "--surface", "wood", "--mass", "0.8",
        "--mu", "0.34", "--pushes", "1", "--yes"]


def velocities(mcap) -> list[np.ndarray]:
    rec = read_recording(mcap)
    assert rec.integrity.ok
    return [p.ee.linear_velocity_mps[:, 1] for p in rec.pushes]


# -- friction incline: one trial has no spread ------------------------------------------------------
def test_a_single_trial_has_an_undefined_std_not_zero(capsys):
    result = measure(33.0, 1.07, [0.91])
    assert result.mu_std is None and result.mu_sem is None
    assert measure(33.0, 1.07, [0.91, 0.93]).mu_std > 0
    assert data_main(["friction", "incline", "--theta", "33", "--distance", "1.07", "--times", "0.91", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["mu_std"] is None and report["mu_sem"] is None and report["n_trials"] == 1
    assert data_main(["friction", "incline", "--theta", "33", "--distance", "1.07", "--times", "0.91"]) == 0
    text = capsys.readouterr().out
    assert "n/a" in text and "± 0.0000" not in text


# -- record real --name stays inside --out ----------------------------------------------------------
@pytest.mark.parametrize("extra", [["--name", "../../x.mcap"], ["--name", "sub/x.mcap"], ["--name", ".."],
                                   ["--object", "../../cube15"]])
def test_record_real_refuses_a_name_that_leaves_out(tmp_path, capsys, extra):
    out = tmp_path / "a" / "b" / "logs"  # ../../x.mcap would land in tmp_path/a: still inside tmp_path
    args = list(REAL)
    if extra[0] == "--object":
        args[args.index("--object") + 1] = extra[1]
    else:
        args += extra
    code = data_main([*args, "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "plain file name" in err, err
    assert not [p for p in tmp_path.rglob("*") if p.is_file()]  # nothing written anywhere


def test_record_real_progress_is_plain_lines_off_a_terminal(tmp_path, capsys):
    assert data_main([*REAL, "--out", str(tmp_path), "--name", "s.mcap"]) == 0
    captured = capsys.readouterr()
    assert "\r" not in captured.err and "\r" not in captured.out
    assert captured.out.splitlines()[0].startswith("push 0: 700 samples")
    assert (tmp_path / "s.mcap").is_file()


# -- franka-csv line endings ------------------------------------------------------------------------
def test_cr_only_line_endings_are_read_as_line_endings(tmp_path):
    folder, runs = make_folder(tmp_path / "logs", runs=2)
    for path in folder.iterdir():
        path.write_bytes(path.read_bytes().replace(b"\r\n", b"\r"))
    result = import_folder(folder, tmp_path / "out")
    assert result.skipped == () and result.mu == 0.3876 and result.mass_kg == 0.512
    for v, run in zip(velocities(result.out), runs, strict=True):
        np.testing.assert_array_equal(v, run.v)


def test_a_ground_truth_without_a_final_line_ending_is_accepted(tmp_path):
    folder, runs = make_folder(tmp_path / "logs", runs=2)
    truth = folder / "ground_truth.csv"
    truth.write_bytes(truth.read_bytes().removesuffix(b"\r\n"))  # as two published folders are
    meta = folder / f"{runs[0].prefix}_metadata.csv"  # any whole file may end so
    meta.write_bytes(meta.read_bytes().removesuffix(b"\r\n"))
    result = import_folder(folder, tmp_path / "out")
    assert (result.mass_kg, result.mu) == (0.512, 0.3876)
    assert [p.iteration for p in result.pushes] == [1, 2] and result.skipped == ()
    code = data_main(["import", "franka-csv", str(folder), "--out", str(tmp_path / "cli"), "--json"])
    assert code == 0


@pytest.mark.parametrize("content, line", [(b"Parameter,Value\r\nM_GT,0.512\r\nMU_G", 3),
                                           (b"Parameter,Value\r\nM_GT,0.512\r\nMU_GT,", 3),
                                           (b"Parameter,Val", 1)])
def test_a_last_line_cut_off_is_still_reported_as_truncated(tmp_path, content, line):
    folder, _ = make_folder(tmp_path / "logs", runs=1)
    (folder / "ground_truth.csv").write_bytes(content)
    with pytest.raises(InputError, match=rf"ground_truth.csv: line {line}: the file ends mid-line.*truncated"):
        import_folder(folder, tmp_path / "out")


def test_a_cut_mid_row_of_a_cr_only_file_is_named_as_truncated(tmp_path):
    folder, runs = make_folder(tmp_path / "logs", runs=2)
    full = folder / f"{runs[0].prefix}_full.csv"
    rows = full.read_bytes().split(b"\r\n")
    full.write_bytes(b"\r".join(rows[:200]) + b"\r" + rows[200][:6])
    result = import_folder(folder, tmp_path / "out")
    (skipped,) = result.skipped
    assert skipped.iteration == 1 and "line 201: the file ends mid-line" in skipped.reason
    assert [p.iteration for p in result.pushes] == [2]


def test_import_out_that_is_a_file_gives_one_line(tmp_path, capsys):
    folder, _ = make_folder(tmp_path / "logs", runs=1)
    existing = tmp_path / "out.txt"
    existing.write_text("x\n")
    assert data_main(["import", "franka-csv", str(folder), "--out", str(existing)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not a folder" in err and existing.read_text() == "x\n"
