"""benchmarks/model.py runs and reports both architectures (a tiny smoke run)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def test_model_benchmark_reports_the_physics_model_with_its_interval():
    result = subprocess.run([sys.executable, str(REPO / "benchmarks" / "model.py"), "--rounds", "1", "--seconds", "0.2",
                             "--inference-iters", "20", "--physics-pushes", "400", "--physics-epochs", "2"],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["cpu_count"] >= 1 and report["torch"]
    assert report["training"]["fast_recipe_step"]["samples_per_s_median"] > 0
    physics = report["physics_model"]
    assert physics["interval_present"] is True
    assert physics["epochs"] == 2 and physics["train_windows"] > 0 and physics["train_samples_per_s"] > 0
    latency = physics["estimate_with_interval_1_thread"]
    assert 0 < latency["median_ms"] <= latency["p99_ms"]
