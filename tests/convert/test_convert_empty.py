"""Issue 11 item 8: convert refuses when every input was skipped; --workers must be positive."""
from __future__ import annotations

import pytest

from phypush_cli.data import main
from phypush_data.convert.build import convert
from phypush_data.dataset import open_dataset
from phypush_data.errors import InputError


@pytest.fixture()
def unreadable(tmp_path):
    folder = tmp_path / "bad"
    folder.mkdir()
    (folder / "junk.mcap").write_bytes(b"this is not an mcap file at all")
    (folder / "empty.mcap").write_bytes(b"")
    (folder / "junk-copy.mcap").write_bytes(b"this is not an mcap file at all")  # a duplicate, also unusable
    return folder


def test_all_skipped_new_dataset_is_refused_and_nothing_published(unreadable, tmp_path, capsys):
    out = tmp_path / "parent" / "ds"
    code = main(["convert", str(unreadable), "--out", str(out), "--workers", "1", "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1, err  # before: exit 0 and an empty dataset
    assert "none of the 3 input recording(s) could be converted" in err and "mcap" in err
    assert not out.exists()
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".ds.tmp-")]  # no staging left over


def test_all_skipped_append_is_refused_and_the_dataset_kept(unreadable, recordings, tmp_path):
    out = tmp_path / "ds"
    convert([recordings / "real-00.mcap"], out, workers=1)
    before = open_dataset(out).content_id
    with pytest.raises(InputError, match="could be converted"):
        convert([unreadable], out, workers=1)
    assert open_dataset(out).content_id == before


def test_inputs_already_in_the_dataset_are_not_a_failure(recordings, tmp_path):
    out = tmp_path / "ds"
    convert([recordings / "real-00.mcap"], out, workers=1)
    report = convert([recordings / "real-00.mcap"], out, workers=1)  # idempotent rerun still fine
    assert report.added_episodes == 0 and [s.status for s in report.sources] == ["already_in_dataset"]


@pytest.mark.parametrize("value", ["-2", "0", "two"])
def test_workers_must_be_a_positive_whole_number(recordings, tmp_path, capsys, value):
    with pytest.raises(SystemExit) as exit_:
        main(["convert", str(recordings / "real-00.mcap"), "--out", str(tmp_path / "ds"), "--workers", value])
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and "--workers" in err and "Traceback" not in err
    assert not (tmp_path / "ds").exists()  # before: -2 was accepted and the dataset written
