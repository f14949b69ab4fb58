"""Metadata files from other labs are read with a size cap: an absurd file is one line, not a full memory."""
from __future__ import annotations

import pytest

from phypush_data.bounded import read_bytes_capped
from phypush_data.dataset import format as dataset_format
from phypush_data.errors import DatasetError, InputError
from phypush_data.real import franka_text
from phypush_data.robot.profile import ProfileError, load_profile
from phypush_data.robot.randomization import RandomizationError, load_randomization


def test_a_file_over_its_cap_is_refused_before_it_is_read(tmp_path):
    f = tmp_path / "big.bin"
    f.write_bytes(b"x" * 2048)
    assert read_bytes_capped(f, 2048, what="x") == b"x" * 2048
    with pytest.raises(InputError, match="more than the"):
        read_bytes_capped(f, 2047, what="the log")


@pytest.mark.parametrize("loader, error", [(load_profile, ProfileError), (load_randomization, RandomizationError)])
def test_huge_profile_and_randomization_files_are_one_line(tmp_path, loader, error):
    f = tmp_path / "huge.toml"
    f.write_bytes(b"# " + b"x" * (1 << 20) + b"\n")
    with pytest.raises(error, match="refusing to read it") as info:
        loader(f)
    assert str(f) in str(info.value) and "\n" not in str(info.value)


def test_huge_csv_and_info_json_are_one_line(tmp_path, monkeypatch):
    csv = tmp_path / "ground_truth.csv"
    csv.write_text("Parameter,Value\r\nM_GT,0.5\r\n" + "#" * 200)
    monkeypatch.setattr(franka_text, "MAX_CSV_BYTES", 100)
    with pytest.raises(InputError, match="refusing to read it"):
        franka_text.read_lines(csv)
    root = tmp_path / "ds"
    (root / "meta").mkdir(parents=True)
    (root / "meta" / "info.json").write_text("{}" + " " * 200)
    monkeypatch.setattr(dataset_format, "MAX_INFO_BYTES", 100)
    with pytest.raises(DatasetError, match="refusing to read it"):
        dataset_format.read_info(root)
