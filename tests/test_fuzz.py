"""The CI fuzz budget: mutated recordings, datasets and CSV folders end in a result or one-line error.

A short, seeded run of benchmarks/fuzz.py (the long run, 10,000+ cases, is the benchmark itself).
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_fuzz_budget_finds_nothing():
    result = subprocess.run([sys.executable, str(REPO / "benchmarks" / "fuzz.py"), "--cases", "900",
                             "--seconds", "40", "--seed", "11"], capture_output=True, text=True, timeout=300)
    report = json.loads(result.stdout)
    failures = [f for t in report["targets"].values() for f in t["failures"]]
    summary = {k: report[k] for k in ("cases", "tracebacks", "hangs", "peak_rss_mb", "slowest_case")}
    assert result.returncode == 0 and report["ok"], (summary, failures[:5])
    assert report["cases"] >= 300  # the budget really ran cases of every target
    assert all(t["cases"] > 0 for t in report["targets"].values())
    assert report["tracebacks"] == 0 and report["hangs"] == 0 and report["rss_ok"]
