"""benchmarks/sim_throughput.py runs and reports what it promises (a tiny smoke run)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def test_throughput_script_reports_rates():
    result = subprocess.run([sys.executable, str(REPO / "benchmarks" / "sim_throughput.py"), "--pushes", "4",
                             "--scenes", "slider", "--contacts", "planar", "--workers", "1"],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["cpu_count"] >= 1 and report["versions"]["mujoco"]
    (row,) = report["results"]
    for key in ("sim_pushes_per_s", "end_to_end_pushes_per_s", "raw_steps_per_s", "overhead_pct",
                "full_dataset_minutes"):
        assert row[key] > 0 or key == "overhead_pct"
    assert row["failed"] == 0
