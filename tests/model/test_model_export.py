"""Issue 13 item 5: `phypush-model export RUN --out DIR` writes a self-describing model folder
(safetensors + JSON + card) that `estimate` uses directly elsewhere; loading runs nothing from it."""
from __future__ import annotations

import json
import shutil
import struct
from pathlib import Path

import numpy as np
import pytest

from phypush_cli.model import main
from phypush_data.errors import InputError
from phypush_model import checkpoint
from phypush_model.estimate import Estimator
from phypush_model.export import export_model

GOLDEN = Path(__file__).resolve().parents[1] / "golden" / "dataset-v1.0"
pytestmark = pytest.mark.skipif(not GOLDEN.is_dir(), reason="golden dataset not present")


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory) -> Path:
    run = tmp_path_factory.mktemp("run") / "run"
    assert main(["train", "--dataset", str(GOLDEN), "--loss", "data", "--recipe", "fast", "--epochs", "1",
                 "--out", str(run), "--no-progress"]) == 0
    return run


@pytest.fixture()
def exported(trained_run, tmp_path) -> Path:
    out = tmp_path / "share" / "model"
    assert main(["export", str(trained_run), "--out", str(out), "--license", "CC-BY-4.0"]) == 0
    return out


def _estimate_json(run: Path, capsys) -> list[dict]:
    capsys.readouterr()
    assert main(["estimate", "--run", str(run), str(GOLDEN), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_folder_is_self_describing_and_pickle_free(exported, trained_run):
    names = sorted(p.name for p in exported.iterdir())
    assert names == ["README.md", "history.json", "metrics.json", "model.json", "model.safetensors",
                     "model_config.json", "run_config.json"]
    index = json.loads((exported / "model.json").read_text())
    run_cfg = json.loads((trained_run / "config.json").read_text())
    assert index["format"] == "phypush-model-folder/1" and index["license"] == "CC-BY-4.0"
    assert index["dataset"]["content_id"] == run_cfg["dataset"]["content_id"]
    assert json.loads((exported / "run_config.json").read_text())["loss"] == run_cfg["loss"]
    assert json.loads((exported / "history.json").read_text())[0]["epoch"] == 0
    assert "val_nrmse_mass" in json.loads((exported / "metrics.json").read_text())["checkpoint_val"]
    card = (exported / "README.md").read_text()
    assert "license: cc-by-4.0" in card and index["dataset"]["content_id"] in card
    from safetensors import safe_open

    with safe_open(str(exported / "model.safetensors"), "pt") as f:
        assert f.metadata()["phypush"] == "phypush-model-folder/1" and len(list(f.keys())) > 10


def test_a_copied_folder_works_with_estimate_elsewhere(exported, trained_run, tmp_path, capsys):
    reference = _estimate_json(trained_run, capsys)
    elsewhere = tmp_path / "other-machine" / "checkout" / "models" / "m"
    shutil.copytree(exported, elsewhere)
    shutil.rmtree(exported)  # nothing may point back at the export or the run
    got = _estimate_json(elsewhere, capsys)
    assert [r["episode_id"] for r in got] == [r["episode_id"] for r in reference]
    np.testing.assert_allclose([r["mass_kg"] for r in got], [r["mass_kg"] for r in reference], rtol=1e-6)
    np.testing.assert_allclose([r["mu"] for r in got], [r["mu"] for r in reference], rtol=1e-6)
    est = Estimator.load(elsewhere)
    assert est.meta["license"] == "CC-BY-4.0" and est.window_len == 60


def test_old_pt_runs_still_load(trained_run):
    model, meta = checkpoint.load_model(trained_run)
    assert meta["format"] == "phypush-model/1" and meta["path"].endswith("best.pt")


def _tamper_header(path: Path) -> None:
    """Rewrite the JSON header of a safetensors file so its first tensor claims far more bytes."""
    raw = path.read_bytes()
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8:8 + n])
    first = next(k for k in header if k != "__metadata__")
    header[first]["data_offsets"][1] += 10 ** 9
    new = json.dumps(header).encode()
    path.write_bytes(struct.pack("<Q", len(new)) + new + raw[8 + n:])


def _resign(folder: Path, name: str) -> None:
    """What a careful attacker would do: update the sha256 in model.json too."""
    index = json.loads((folder / "model.json").read_text())
    index["sha256"][name] = checkpoint.sha256_file(folder / name)
    (folder / "model.json").write_text(json.dumps(index))


def test_a_tampered_safetensors_header_is_one_line(exported, tmp_path, capsys):
    window = tmp_path / "w.npy"
    np.save(window, np.full(60, 0.08))
    _tamper_header(exported / "model.safetensors")
    capsys.readouterr()
    assert main(["estimate", "--run", str(exported), str(window)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "sha256" in err and "model.safetensors" in err
    _resign(exported, "model.safetensors")
    assert main(["estimate", "--run", str(exported), str(window)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "not a valid safetensors file" in err and "Traceback" not in err


def test_weights_that_do_not_fit_the_config_are_one_line(exported):
    cfg = json.loads((exported / "model_config.json").read_text())
    cfg["d_model"] = 32
    (exported / "model_config.json").write_text(json.dumps(cfg))
    _resign(exported, "model_config.json")
    with pytest.raises(InputError, match="do not match model_config.json"):
        checkpoint.load_model(exported)


def test_export_needs_a_licence_and_never_replaces_other_folders(trained_run, tmp_path):
    with pytest.raises(InputError, match="--license"):
        export_model(trained_run, tmp_path / "m", license="unspecified")
    other = tmp_path / "notes"
    other.mkdir()
    (other / "x.txt").write_text("keep")
    with pytest.raises(InputError, match="not an exported model folder"):
        export_model(trained_run, other, license="MIT")
    report = export_model(trained_run, tmp_path / "m")  # the golden dataset's own licence
    assert report.license == "CC0-1.0"
    with pytest.raises(InputError, match="--overwrite"):
        export_model(trained_run, tmp_path / "m")
    export_model(trained_run, tmp_path / "m", overwrite=True)
