"""A conversion killed midway leaves no half-written dataset; the rerun equals an uninterrupted run."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from phypush_data.convert.build import convert
from phypush_data.dataset import open_dataset
from phypush_data.dataset.manifest import read_manifest
from phypush_data.dataset.staging import locked
from phypush_data.errors import DatasetError


def kill_midway(inputs: list[Path], out: Path) -> None:
    """Start the CLI, SIGKILL its whole process group once the first part file exists."""
    cmd = [sys.executable, "-m", "phypush_cli.data", "convert", *map(str, inputs), "--out", str(out),
           "--workers", "1", "--no-progress"]
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    try:
        while time.monotonic() < deadline:
            if any(out.parent.glob(f".{out.name}.tmp-*/.parts/*.parquet")):
                break
            if proc.poll() is not None:
                pytest.fail(f"conversion ended before it could be killed: {proc.stderr.read().decode()}")
            time.sleep(0.002)
        else:
            pytest.fail("no part file appeared within 60 s")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        proc.stderr.close()


def test_killed_conversion_leaves_nothing_and_rerun_is_identical(recordings, dataset, tmp_path):
    out = tmp_path / "sim"  # same folder name as the reference dataset: same default name, same bytes
    kill_midway([recordings], out)
    reference, _ = dataset
    if out.exists():  # the kill landed after the final rename (a very slow machine): complete anyway
        assert read_manifest(out) == read_manifest(reference)
        return
    assert list(tmp_path.glob(".sim.tmp-*")), "the killed run should have left its temp folder"
    report = convert([recordings], out, workers=1)
    assert report.content_id == open_dataset(reference).content_id
    assert read_manifest(out) == read_manifest(reference)
    assert not list(tmp_path.glob(".sim.tmp-*")) and not list(tmp_path.glob(".sim.old-*"))


def test_killed_append_keeps_the_previous_version(recordings, tmp_path):
    out = tmp_path / "grow"
    first = convert([recordings / "sim-00.mcap"], out, workers=1)
    kill_midway([recordings / "sim-00.mcap", recordings / "sim-01.mcap", recordings / "sim-02.mcap"], out)
    ds = open_dataset(out)
    assert ds.content_id == first.content_id
    ds.verify()
    again = convert([recordings / "sim-00.mcap", recordings / "sim-01.mcap", recordings / "sim-02.mcap"], out, workers=2)
    ref = tmp_path / "ref" / "grow"
    convert([recordings / "sim-00.mcap"], ref, workers=1)
    uninterrupted = convert([recordings / "sim-00.mcap", recordings / "sim-01.mcap", recordings / "sim-02.mcap"],
                            ref, workers=1)
    assert again.content_id == uninterrupted.content_id


def test_a_target_renamed_away_by_a_killed_publish_is_restored(recordings, tmp_path):
    out = tmp_path / "ds"
    first = convert([recordings / "sim-00.mcap"], out, workers=1)
    os.rename(out, tmp_path / ".ds.old-999-deadbeef")  # killed between the two renames of publish
    with locked(out):
        pass
    assert open_dataset(out).content_id == first.content_id


def test_second_writer_is_refused(recordings, tmp_path):
    out = tmp_path / "ds"
    with locked(out):
        with pytest.raises(DatasetError, match="another process"):
            convert([recordings / "sim-00.mcap"], out, workers=1)
