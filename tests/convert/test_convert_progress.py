"""`convert` into a log file: the progress bar stays quiet off a terminal (no thousands of `\\r`)."""
from __future__ import annotations

import subprocess
import sys

from phypush_data.convert import synthetic


def test_convert_progress_writes_no_carriage_returns_into_a_log(tmp_path):
    rec = synthetic.write_recording(tmp_path / "pushes.mcap", range(4), seed=2)
    log = tmp_path / "convert.log"
    with open(log, "w") as stderr:
        subprocess.run([sys.executable, "-m", "phypush_cli.data", "convert", str(rec), "--out", str(tmp_path / "ds")],
                       stderr=stderr, stdout=subprocess.DEVNULL, check=True, timeout=120)
    assert "\r" not in log.read_text()
    assert (tmp_path / "ds" / "meta" / "info.json").is_file()
