"""A recording process SIGKILLed in the middle of push k keeps pushes 0..k-1 recoverable."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

from phypush_cli.data import main as data_main
from phypush_data.recording import read_recording

RECORDER_SCRIPT = textwrap.dedent("""
    import sys, time
    import numpy as np
    sys.path.insert(0, {tests!r})
    from factories import ee_samples, header, session, truth_samples, PERIOD_NS
    from phypush_data.recording import Recorder
    with Recorder(sys.argv[1], session()) as rec:
        for k in range(1000):
            t0 = k * 300 * PERIOD_NS
            with rec.push(header(k), t_start_ns=t0) as push:
                push.add_ee(ee_samples(100, t0))          # first half of the push
                push.add_truth(truth_samples(100, t0))
                if k == 3:
                    print("MIDPUSH", flush=True)
                    time.sleep(60)                        # killed here, inside push 3
                push.add_ee(ee_samples(100, t0 + 100 * PERIOD_NS))
            print("DONE", k, flush=True)
""")


def _record_until_killed(path: Path) -> None:
    script = RECORDER_SCRIPT.format(tests=str(Path(__file__).resolve().parent.parent))
    proc = subprocess.Popen([sys.executable, "-c", script, str(path)], stdout=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        for line in proc.stdout:
            if line.startswith("MIDPUSH") or time.monotonic() > deadline:
                break
        # make push 3's first block reach the chunk buffer, then kill without any cleanup
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL


def test_sigkill_mid_push_recovers_exactly_completed_pushes(tmp_path, capsys):
    damaged = tmp_path / "crashed.mcap"
    _record_until_killed(damaged)

    assert data_main(["inspect", str(damaged), "--json"]) == 1  # DAMAGED: intact pushes listed, exit 1
    report = json.loads(capsys.readouterr().out)
    assert report["integrity"]["truncated"] is True
    assert report["integrity"]["summary_present"] is False
    assert report["pushes"] == 3

    fixed = tmp_path / "fixed.mcap"
    assert data_main(["doctor", str(damaged)]) == 1
    assert "truncated" in capsys.readouterr().out
    assert data_main(["doctor", str(damaged), "--recover", str(fixed)]) == 0
    rec = read_recording(fixed)
    assert rec.integrity.ok and rec.integrity.summary_present
    assert [p.header.push_id for p in rec.pushes] == [0, 1, 2]
    assert all(len(p.ee) == 200 and len(p.truth) == 100 for p in rec.pushes)
    # the salvaged pushes are the same data as the readable part of the damaged file
    salvaged = read_recording(damaged)
    for a, b in zip(salvaged.pushes, rec.pushes):
        assert a.ee.linear_velocity_mps.tobytes() == b.ee.linear_velocity_mps.tobytes()
        assert a.header == b.header
