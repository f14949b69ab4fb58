"""Static figures: `inspect --plot` works headless for a push, a recording and a dataset."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from phypush_cli.data import main
from phypush_data.replay import plots
from phypush_data.replay.pushes import PushEstimate, iter_replay_pushes
from replay_pushes import write_recording

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _is_png(path: Path, min_bytes: int = 20_000) -> bool:
    return path.read_bytes()[:8] == PNG_MAGIC and path.stat().st_size > min_bytes


@pytest.fixture(scope="module")
def recs(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("plots")
    return {"one": write_recording(root / "one.mcap", [(1.2, 0.4)]),
            "many": write_recording(root / "many.mcap", [(0.3, 0.2), (1.0, 0.35), (2.7, 0.6)], n=120, contact=40),
            "real": write_recording(root / "real.mcap", [(0.5, 0.43), (1.4, 0.26)], real=True, n=120, contact=40)}


def test_inspect_plot_of_a_one_push_recording(recs, tmp_path, capsys):
    out = tmp_path / "push.png"  # inspect --plot writes into an existing folder only
    assert main(["inspect", str(recs["one"]), "--plot", str(out)]) == 0
    assert _is_png(out)


def test_collection_figure_of_recordings_and_of_a_folder(recs, tmp_path):
    assert _is_png(plots.plot_path(recs["many"], tmp_path / "many.png"))
    assert _is_png(plots.plot_path(recs["one"].parent, tmp_path / "folder.png"))


def test_push_figure_with_model_attention(recs, tmp_path):
    push = next(iter_replay_pushes(recs["real"]))
    attn = np.full(60, 1 / 60)
    out = plots.push_figure(push, tmp_path / "est.png", PushEstimate(0.6, 0.4, attn, attn))
    assert _is_png(out)


def test_dataset_figure(recs, tmp_path):
    convert = pytest.importorskip("phypush_data.convert").convert
    dataset = tmp_path / "ds"
    convert([recs["many"], recs["real"]], dataset, workers=1)
    out = tmp_path / "ds.png"
    assert main(["inspect", str(dataset), "--plot", str(out)]) == 0
    assert _is_png(out)


def test_window_sample_is_bounded_and_uniform(monkeypatch):
    monkeypatch.setattr(plots, "MAX_DRAWN_WINDOWS", 10)
    c = plots.Collection()
    for i in range(1000):
        c.add_window(np.full(60, float(i)), 1.0, 0.3)
    drawn = sorted(w[0] for w in c.windows)
    assert len(drawn) == 10 and c.n_windows == 1000
    assert drawn[-1] > 500  # not just the first ten
