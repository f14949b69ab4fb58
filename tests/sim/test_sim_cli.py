"""`phypush-data record sim`: arguments, summary line, JSON, errors as one line + exit 2."""
from __future__ import annotations

import argparse
import json

import pytest

from phypush_cli import record_sim
from phypush_cli.data import main as data_main
from phypush_data.errors import InputError

FAST = ["--scene", "slider", "--contact", "planar", "--no-progress"]


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="record")
    record_sim.register(p.add_subparsers())
    return p


def test_json_summary_and_files(tmp_path, capsys):
    args = parser().parse_args(["sim", "--n", "4", "--out", str(tmp_path), "--seed", "5", "--json", *FAST])
    assert args.func(args) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["n_pushes"] == 4 and summary["n_ok"] == 4 and summary["n_failed"] == 0
    assert summary["shards_written"] == 1 and summary["workers"] >= 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["shard-00000.mcap", "sim_config.json"]
    config = json.loads((tmp_path / "sim_config.json").read_text())["generation"]
    assert config["seed"] == 5 and config["push"]["scene"] == "slider" and config["push"]["contact"] == "planar"


def test_summary_line_and_ranges(tmp_path, capsys):
    args = parser().parse_args(["sim", "--n", "2", "--out", str(tmp_path), "--mass-range", "1", "1.5",
                                "--mu-range", "0.3", "0.4", "--speed", "0.1", "--workers", "1", *FAST])
    assert args.func(args) == 0
    line = capsys.readouterr().out.strip()
    assert "\n" not in line and line.startswith("2 pushes in") and "2 ok, 0 failed" in line
    push = json.loads((tmp_path / "sim_config.json").read_text())["generation"]["push"]
    assert push["mass_range_kg"] == [1.0, 1.5] and push["mu_range"] == [0.3, 0.4] and push["speed_mps"] == 0.1


def test_bad_input_raises_toolkit_error(tmp_path):
    args = parser().parse_args(["sim", "--n", "2", "--out", str(tmp_path), "--mass-range", "2", "1", *FAST])
    with pytest.raises(InputError, match="mass_range"):
        args.func(args)


def test_dispatcher_turns_errors_into_one_line(tmp_path, capsys):
    code = data_main(["record", "sim", "--n", "0", "--out", str(tmp_path), *FAST])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "\n" not in err and "number of pushes" in err


def test_help_shows_examples(capsys):
    with pytest.raises(SystemExit):
        parser().parse_args(["sim", "--help"])
    out = capsys.readouterr().out
    assert "examples:" in out and "phypush-data record sim --n" in out and "--mass-range" in out
