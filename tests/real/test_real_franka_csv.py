"""Importer of the published Franka CSV layout, on fixtures we write ourselves (franka_layout.py)."""
from __future__ import annotations

import json

import numpy as np
import pytest
from franka_layout import make_folder, make_run, write_run

from phypush_cli.data import main as data_main
from phypush_data.window import locate_window
from phypush_data.errors import InputError, RecordingError
from phypush_data.real.franka_csv import CONTEXT_MISMATCH, CONTEXT_ONLY, import_folder, import_folders
from phypush_data.recording import read_recording
from phypush_data.records import EventKind, MassSource, MuSource, Source


def _pushes(path):
    rec = read_recording(path)
    assert rec.integrity.ok
    return rec


def test_clean_folder_round_trip(tmp_path):
    folder, runs = make_folder(tmp_path / "logs", "toy_cube_0.512_felt_soft", mass="0.512", mu="0.3876")
    result = import_folder(folder, tmp_path / "out")
    assert result.out == tmp_path / "out" / "toy_cube_0.512_felt_soft.mcap"
    assert (result.object_id, result.surface_id, result.mass_kg, result.mu) == ("toy_cube", "felt_soft", 0.512, 0.3876)
    assert [p.iteration for p in result.pushes] == [1, 2, 3] and result.skipped == ()
    rec = _pushes(result.out)
    assert rec.session.source is Source.REAL and rec.session.sample_rate_hz == 100.0
    for push, run in zip(rec.pushes, runs):
        h = push.header
        assert h.push_id == run.iteration and h.object_id == "toy_cube" and h.surface_id == "felt_soft"
        assert h.direction == (0.0, 1.0, 0.0) and h.commanded_speed_mps == 0.08 and h.geometry.shape == "box"
        assert (h.labels.mass_kg, h.labels.mass_source) == (0.512, MassSource.SCALE)
        assert (h.labels.mu, h.labels.mu_source) == (0.3876, MuSource.INCLINE)
        assert push.truth is None and push.quality_flags == ()
        # the velocity is the CSV's, bit for bit (CRLF files), along +Y; the command 0.08 along +Y
        np.testing.assert_array_equal(push.ee.linear_velocity_mps[:, 1], run.v)
        np.testing.assert_array_equal(push.ee.linear_velocity_mps[:, [0, 2]], 0.0)
        np.testing.assert_array_equal(push.ee.cmd_linear_velocity_mps, np.tile([0.0, 0.08, 0.0], (len(run.v), 1)))
        assert np.all(np.diff(push.ee.t_ns) == 10_000_000)
        ref = push.event(EventKind.REFERENCE_WINDOW)
        assert (ref.sample_index, ref.window_length) == (run.inf_start, 60)
        assert ref.t_ns == push.ee.t_ns[run.inf_start] and f"GLOBAL_IMPACT_STEP={run.t_min}" in ref.detail
        assert push.event(EventKind.CONTACT) is None  # the contact is ours to find
    assert not list((tmp_path / "out").glob(".*"))  # no temporary file left behind


@pytest.mark.parametrize("seed0", [0, 100, 200])
@pytest.mark.parametrize("dip_mps", [0.012, 0.026])
def test_our_window_reproduces_the_published_inference_window(tmp_path, seed0, dip_mps):
    folder, runs = make_folder(tmp_path / "logs", runs=5, seed0=seed0, dip_mps=dip_mps)
    rec = _pushes(import_folder(folder, tmp_path / "out").out)
    for push, run in zip(rec.pushes, runs):
        located = locate_window(push.ee.linear_velocity_mps[:, 1])  # what convert does, no CONTACT event
        assert abs(located.start - push.event(EventKind.REFERENCE_WINDOW).sample_index) <= 1
        assert located.start == run.inf_start


@pytest.mark.parametrize("mu_text", ["None", "N/A"])
def test_unknown_mu(tmp_path, mu_text):
    folder, _ = make_folder(tmp_path / "logs", "tin_can_0.2_wood_rough", mass="0.2", mu=mu_text, runs=1)
    result = import_folder(folder, tmp_path / "out")
    labels = _pushes(result.out).pushes[0].header.labels
    assert result.mu is None and labels.mu is None and labels.mu_source is MuSource.UNKNOWN
    assert _pushes(result.out).pushes[0].header.geometry.shape == "unknown"  # only the cube's size is known


def test_missing_full_csv_falls_back_to_the_context(tmp_path):
    folder, runs = make_folder(tmp_path / "logs", runs=2)
    (folder / f"{runs[1].prefix}_full.csv").unlink()
    result = import_folder(folder, tmp_path / "out")
    assert result.pushes[1].velocity_file.endswith("_100steps.csv") and CONTEXT_ONLY in result.pushes[1].flags
    push = _pushes(result.out).pushes[1]
    run = runs[1]
    assert len(push.ee) == 100 and push.quality_flags == (CONTEXT_ONLY,)
    np.testing.assert_array_equal(push.ee.linear_velocity_mps[:, 1], run.v[run.ctx_start: run.ctx_start + 100])
    assert push.event(EventKind.REFERENCE_WINDOW).sample_index == 20
    # absolute timing kept: sample k of the context is step CTX_START + k
    first_full = _pushes(result.out).pushes[0].ee.t_ns[0]
    assert push.ee.t_ns[0] - first_full == 30 * 10**9 + run.ctx_start * 10_000_000  # runs stamped 30 s apart


def _truncate_mid_line(path, keep_lines: int) -> None:
    data = path.read_bytes().split(b"\r\n")
    path.write_bytes(b"\r\n".join(data[:keep_lines]) + b"\r\n" + data[keep_lines][:5])


def test_bad_pushes_are_skipped_with_file_and_line_the_good_ones_imported(tmp_path):
    folder, runs = make_folder(tmp_path / "logs", runs=5)
    _truncate_mid_line(folder / f"{runs[0].prefix}_full.csv", 400)  # cut off mid-row
    rows = (folder / f"{runs[1].prefix}_full.csv").read_bytes().split(b"\r\n")
    (folder / f"{runs[1].prefix}_full.csv").write_bytes(b"\r\n".join(rows[:300]) + b"\r\n")  # cut at a row end
    rows = (folder / f"{runs[2].prefix}_full.csv").read_bytes().decode().split("\r\n")
    rows[42] = rows[42].replace(".", ",", 1)  # a malformed row: one value too many
    (folder / f"{runs[2].prefix}_full.csv").write_bytes("\r\n".join(rows).encode())
    (folder / f"{runs[3].prefix}_metadata.csv").unlink()
    _truncate_mid_line(folder / f"{runs[4].prefix}_100steps.csv", 50)  # redundant with a good _full.csv
    result = import_folder(folder, tmp_path / "out")
    assert [p.iteration for p in result.pushes] == [5] and result.pushes[0].flags == (CONTEXT_MISMATCH,)
    assert f"iter5: {folder / runs[4].prefix}_100steps.csv: line 51" in result.warnings[0]
    reasons = {s.iteration: s.reason for s in result.skipped}
    assert f"{runs[0].prefix}_full.csv: line 401" in reasons[1] and "truncated" in reasons[1]
    assert f"{runs[1].prefix}_full.csv" in reasons[2] and "TOTAL_STEPS" in reasons[2]
    assert f"{runs[2].prefix}_full.csv: line 43" in reasons[3]
    assert "missing _metadata.csv" in reasons[4]
    assert [p.header.push_id for p in _pushes(result.out).pushes] == [5]


@pytest.mark.parametrize("name, problem", [
    ("cube_heavy_rubber", "does not parse"),
    ("cube_0.5_rubber", "ground_truth.csv"),
])
def test_folder_level_problems_raise(tmp_path, name, problem):
    folder = tmp_path / name
    folder.mkdir()
    write_run(folder, make_run(1), object_id="cube", surface="rubber")
    with pytest.raises(InputError, match=problem) as err:
        import_folders([folder], tmp_path / "out")
    assert str(folder) in str(err.value)
    assert not (tmp_path / "out").exists()  # nothing written


def test_malformed_ground_truth_names_the_line(tmp_path):
    folder, _ = make_folder(tmp_path / "logs", runs=1)
    (folder / "ground_truth.csv").write_bytes(b"Parameter,Value\r\nM_GT,heavy\r\nMU_GT,0.3\r\n")
    with pytest.raises(InputError, match=r"ground_truth.csv: line 2: M_GT = 'heavy' is not a number"):
        import_folder(folder, tmp_path / "out")


def test_existing_output_needs_overwrite_and_clocks_never_overlap(tmp_path):
    folder, runs = make_folder(tmp_path / "logs", runs=2)
    for run in runs:  # the same timestamp for both runs: the importer must keep the pushes apart
        for kind in ("full", "100steps", "metadata"):
            (folder / f"{run.prefix}_{kind}.csv").rename(folder / f"iter{run.iteration}_20250101-120000_{kind}.csv")
    import_folder(folder, tmp_path / "out")
    with pytest.raises(InputError, match="--overwrite"):
        import_folders([folder], tmp_path / "out")
    result = import_folders([folder], tmp_path / "out", overwrite=True)[0]
    pushes = _pushes(result.out).pushes
    assert pushes[1].ee.t_ns[0] > pushes[0].ee.t_ns[-1] and "shifted" in pushes[1].header.notes


def test_cli_import_json_and_exit_codes(tmp_path, capsys):
    good, _ = make_folder(tmp_path / "logs", "toy_cube_0.512_felt_soft", runs=2)
    bad, runs = make_folder(tmp_path / "logs", "tin_can_0.3_wood_rough", mass="0.3", mu="None", runs=2)
    _truncate_mid_line(bad / f"{runs[0].prefix}_full.csv", 10)
    rc = data_main(["import", "franka-csv", str(good), str(bad), "--out", str(tmp_path / "out"), "--json"])
    report = json.loads(capsys.readouterr().out)
    assert rc == 1 and report["pushes_imported"] == 3 and report["pushes_skipped"] == 1
    assert "line 11" in report["folders"][1]["skipped"][0]["reason"]
    rc = data_main(["import", "franka-csv", str(tmp_path / "logs"), "--out", str(tmp_path / "out2")])
    err = capsys.readouterr().err
    assert rc == 2 and "does not parse" in err and len(err.strip().splitlines()) == 1


def test_lf_line_endings_read_the_same(tmp_path):
    folder, runs = make_folder(tmp_path / "logs", runs=1)
    for path in folder.iterdir():
        path.write_bytes(path.read_bytes().replace(b"\r\n", b"\n"))
    push = _pushes(import_folder(folder, tmp_path / "out").out).pushes[0]
    np.testing.assert_array_equal(push.ee.linear_velocity_mps[:, 1], runs[0].v)


def test_a_failed_write_leaves_neither_the_file_nor_a_temporary(tmp_path, monkeypatch):
    folder, _ = make_folder(tmp_path / "logs", runs=2)
    from phypush_data.recording import writer

    def broken_add_ee(self, samples):
        raise OSError("disk full")

    monkeypatch.setattr(writer.PushWriter, "add_ee", broken_add_ee)
    with pytest.raises(RecordingError, match="disk full"):
        import_folder(folder, tmp_path / "out")
    assert list((tmp_path / "out").iterdir()) == []
