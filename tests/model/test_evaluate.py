"""evaluate(): report.json shape, Table I/II/III in report.md, PNGs, domain selection."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from phypush_data.errors import InputError
from phypush_model.config import ModelConfig, recipe
from phypush_model.data import load_windows
from phypush_model.evaluate import domain_masks, evaluate
from phypush_model.train import train

TINY = ModelConfig(d_model=16, n_heads=2, n_layers=1, d_ff=32, stream_hidden=16, head_hidden=16)
DOMAINS = {"test", "ood_m", "ood_mu", "ood_m_mu", "ood"}
KEYS = {"nrmse_mass", "nrmse_mu", "bias_mass", "bias_mu", "n"}


@pytest.fixture(scope="module")
def runs(synthetic_dataset, tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    tc = dataclasses.replace(recipe("fast", epochs=1, batch_size=64), eval_every=1)
    out = {}
    for name, loss, targets in (("force", "force", "both"), ("mass-only", "force", "mass"),
                                ("mu-only", "force", "mu")):
        train(synthetic_dataset, loss, out=root / name, train_config=tc, progress=False,
              model_config=dataclasses.replace(TINY, targets=targets))
        out[name] = root / name
    return out


def test_domain_masks(synthetic_dataset):
    ws = load_windows(synthetic_dataset)
    masks = domain_masks(ws)
    assert set(masks) == {"test", "ood_m", "ood_mu", "ood_m_mu"}
    assert not (masks["test"] & (ws.split != "test")).any()
    assert (ws.domain[masks["ood_m"]] == "ood_m").all()
    total = sum(m.sum() for m in masks.values())
    assert total == ((ws.domain != "seen") | (ws.split == "test")).sum()


def test_report_shape_tables_and_plots(synthetic_dataset, runs, tmp_path):
    report = evaluate(synthetic_dataset, list(runs.values()), ["mean", "range", "morrf", "analytic"],
                      out=tmp_path)
    on_disk = json.loads((tmp_path / "report.json").read_text())
    assert on_disk["models"].keys() == report["models"].keys()
    assert set(on_disk["models"]) == {"force", "mass-only", "mu-only", "mean", "range", "morrf", "analytic"}
    for name, cells in on_disk["models"].items():
        assert set(cells) == DOMAINS, name
        for cell in cells.values():
            assert KEYS <= set(cell)
    assert on_disk["models"]["mass-only"]["test"]["nrmse_mu"] is None  # NaN -> null
    ood = on_disk["models"]["mean"]
    want = np.mean([ood[d]["nrmse_mass"] for d in ("ood_m", "ood_mu", "ood_m_mu")])
    assert ood["ood"]["nrmse_mass"] == pytest.approx(want)
    assert ood["ood"]["n"] == sum(ood[d]["n"] for d in ("ood_m", "ood_mu", "ood_m_mu"))
    assert on_disk["models"]["range"]["test"]["nrmse_mass"] < 0.01  # test labels ~ inside the train range
    assert on_disk["meta"]["morrf"]["privileged"] and on_disk["meta"]["range"]["oracle"]
    md = (tmp_path / "report.md").read_text()
    for heading in ("Table I", "Bias", "Table II", "Table III", "per true-mass bin"):
        assert heading in md, heading
    assert "morrf †" in md and "privileged" in md and "range ‡" in md
    assert "m only (mass-only)" in md and "μ only (mu-only)" in md
    for name in on_disk["models"]:
        assert (tmp_path / f"scatter-{name}.png").stat().st_size > 1000
    assert on_disk["physics_r2"]["range"]["test"]["newton"] > 0.99
    assert len(on_disk["mass_bins"]["force"]) == 14


def test_evaluate_refuses_nothing_and_unknown(synthetic_dataset, tmp_path):
    with pytest.raises(InputError):
        evaluate(synthetic_dataset, [], [], out=tmp_path)
    with pytest.raises(InputError, match="unknown baseline"):
        evaluate(synthetic_dataset, [], ["oracle"], out=tmp_path)
