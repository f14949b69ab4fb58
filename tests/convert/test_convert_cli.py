"""The convert / merge / friction commands and the inclined-plane μ."""
from __future__ import annotations

import json
import math

import pytest

from phypush_cli.data import main
from phypush_data.errors import InputError
from phypush_data.real.incline import incline_labels, incline_mu, measure
from phypush_data.records import InclineMeasurement, MassSource, MuSource


def run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_convert_inspect_merge_round_trip(recordings, tmp_path, capsys):
    code, out, _ = run(capsys, "convert", str(recordings / "sim-00.mcap"), str(recordings / "real-00.mcap"),
                       "--out", str(tmp_path / "a"), "--workers", "1", "--no-progress")
    assert code == 0 and "104 push(es) added" in out and "content id" in out
    first_id = out.split("content id ")[1].split()[0]
    code, out, _ = run(capsys, "convert", str(recordings / "sim-00.mcap"), str(recordings / "real-00.mcap"),
                       "--out", str(tmp_path / "a"), "--no-progress")
    assert code == 0 and "0 push(es) added" in out and f"content id {first_id}" in out  # idempotent rerun
    code, out, _ = run(capsys, "convert", str(recordings / "sim-01.mcap"), "--out", str(tmp_path / "b"), "--json",
                       "--license", "CC-BY-4.0", "--seed", "5")
    report = json.loads(out)
    assert code == 0 and report["added_episodes"] == 100 and report["counts"]["episodes"] == 100
    code, out, _ = run(capsys, "inspect", str(tmp_path / "b"), "--json")
    assert json.loads(out)["content_id"] == report["content_id"]
    code, out, _ = run(capsys, "merge", str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(tmp_path / "m"),
                       "--json", "--license", "CC-BY-4.0")  # a is unlicensed: the merge needs one
    merged = json.loads(out)
    assert code == 0 and merged["episodes"] == 204 and len(merged["inputs"]) == 2


def test_convert_flags_and_config(recordings, tmp_path, capsys):
    cfg = tmp_path / "rules.toml"
    cfg.write_text('[splits]\nmethod = "shuffle"\n[splits.fractions]\ntrain = 0.6\nval = 0.2\ntest = 0.2\n')
    code, out, _ = run(capsys, "convert", str(recordings / "real-00.mcap"), "--out", str(tmp_path / "r"),
                       "--window", "50", "--pre-contact", "4", "--smoothing", "5", "--config", str(cfg), "--json")
    info = json.loads((tmp_path / "r" / "meta" / "info.json").read_text())
    assert code == 0 and info["window"]["length"] == 50 and info["window"]["pre_contact"] == 4
    assert info["window"]["smoothing"]["samples"]["real"] == 5 and info["splits"]["method"] == "shuffle"


def test_cli_errors_are_one_line(tmp_path, capsys):
    code, _, err = run(capsys, "convert", str(tmp_path / "missing.mcap"), "--out", str(tmp_path / "x"))
    assert code == 2 and err.count("\n") == 1 and "no such file" in err
    code, _, err = run(capsys, "friction", "incline", "--theta", "95", "--distance", "1", "--times", "1")
    assert code == 2 and "between 0° and 90°" in err


def test_friction_incline_json(capsys):
    code, out, _ = run(capsys, "friction", "incline", "--theta", "33", "--distance", "1.07", "--times", "0.91",
                       "0.93", "0.90", "--json")
    d = json.loads(out)
    assert code == 0 and len(d["mu_trials"]) == 3
    expected = [math.tan(math.radians(33)) - 2 * 1.07 / (9.81 * t * t * math.cos(math.radians(33)))
                for t in (0.91, 0.93, 0.90)]
    assert d["mu_trials"] == pytest.approx(expected) and d["mu_mean"] == pytest.approx(sum(expected) / 3)
    assert d["mu_std"] == pytest.approx(__import__("statistics").stdev(expected))
    code, out, _ = run(capsys, "friction", "incline", "--theta", "33", "--distance", "1.07", "--times", "0.91")
    assert code == 0 and "μ = " in out


@pytest.mark.parametrize("theta,d,times,match", [
    (0.0, 1.0, [1.0], "between 0° and 90°"), (90.0, 1.0, [1.0], "between 0° and 90°"),
    (30.0, 0.0, [1.0], "d = 0.0 m must be > 0"), (30.0, 1.0, [1.0, 0.0], "trial 2: slide time"),
    (30.0, 1.0, [-1.0], "must be > 0"), (30.0, 1.0, [1.0, 0.3], r"trial 2: t = 0.3 s implies μ = .* < 0"),
    (30.0, 1.0, [], "at least one")])
def test_incline_rejects_impossible_measurements(theta, d, times, match):
    with pytest.raises(InputError, match=match):
        incline_mu(theta, d, times)


def test_incline_labels_carry_provenance():
    m = InclineMeasurement(31.5, 0.75, (1.2, 1.25, 1.22))
    labels = incline_labels(m, mass_kg=0.498)
    assert labels.mu_source is MuSource.INCLINE and labels.incline == m and labels.mass_source is MassSource.SCALE
    assert labels.mu == pytest.approx(measure(31.5, 0.75, [1.2, 1.25, 1.22]).mu_mean)
    assert incline_labels(m).mass_kg is None
