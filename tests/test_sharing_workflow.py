"""README "Sharing across labs": the workflow's commands run as written, in order, and do what they say."""
from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent


def _workflow_commands() -> list[list[str]]:
    text = (ROOT / "README.md").read_text()
    section = text.split("## Sharing across labs", 1)[1]
    block = re.search(r"```bash\n(.*?)```", section, re.S).group(1)
    return [shlex.split(line) for line in block.splitlines() if line.strip() and not line.startswith("#")]


def test_sharing_workflow_runs_as_written(tmp_path):
    commands = _workflow_commands()
    assert [c[0] for c in commands].count("phypush-model") >= 5
    env = {**os.environ, "OMP_NUM_THREADS": "1", "HF_DATASETS_OFFLINE": "1"}
    for argv in commands:
        result = subprocess.run([str(BIN / argv[0]), *argv[1:]], cwd=tmp_path, env=env, capture_output=True,
                                text=True, timeout=600)
        assert result.returncode == 0, (argv, result.stderr[-2000:])
    # lab B compared its run with lab A's shared model on the same windows
    report = json.loads((tmp_path / "lab_b" / "report" / "report.json").read_text())
    assert {"force", "model", "range"} <= set(report["models"])
    assert (tmp_path / "lab_a" / "model" / "model.safetensors").is_file()
    assert (tmp_path / "lab_a" / "lerobot" / "meta" / "info.json").is_file()
    estimates = json.loads(result.stdout)
    assert len(estimates) > 0 and all(r.get("mass_kg", 0) > 0 for r in estimates if not r.get("error"))
    pooled = json.loads((tmp_path / "lab_b" / "pooled" / "meta" / "info.json").read_text())
    assert pooled["license"] == "CC-BY-4.0"
