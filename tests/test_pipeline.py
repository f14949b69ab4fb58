"""The README's main job runs end to end (tiny size): simulate, convert, train, evaluate."""
from __future__ import annotations

import json

from phypush_cli.model import main as model_main


def test_pipeline_end_to_end(tmp_path, capsys):
    out = tmp_path / "demo"
    args = ["pipeline", "--out", str(out), "--pushes", "160", "--epochs", "2", "--losses", "force",
            "--baselines", "mean", "--json"]
    assert model_main(args) == 0
    report = json.loads(capsys.readouterr().out)
    assert set(report["models"]) == {"force", "mean"}
    assert report["models"]["force"]["test"]["n"] > 0
    assert (out / "report" / "report.md").is_file() and (out / "runs" / "force" / "best.pt").is_file()
    # rerunning resumes every step instead of redoing it
    assert model_main(args) == 0
