"""Issue 14: the ``physics`` architecture next to the Transformer: --model selection, checkpoints
that name their architecture (old runs still load), export, and the physics features themselves."""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from phypush_cli.model import main
from phypush_data.errors import InputError
from phypush_model import checkpoint
from phypush_model.config import ModelConfig, PhysicsConfig, RunConfig, recipe
from phypush_model.data import load_windows
from phypush_model.estimate import Estimator
from phypush_model.features import PhysicsFeatures, deficit_mps, log_stats, position_lag_m
from phypush_model.model import PhyPushEstimator
from phypush_model.physics import PhysicsEstimator
from phypush_model.train import train

TINY = ModelConfig(d_model=16, n_heads=2, n_layers=1, d_ff=32, stream_hidden=16, head_hidden=16)
FAST = dataclasses.replace(recipe("fast", epochs=4, batch_size=64), eval_every=1)


def nrmse(pred, true, value_range):
    return float(np.sqrt(np.mean((pred - true) ** 2)) / value_range)


@pytest.fixture(scope="module")
def physics_run(synthetic_dataset, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("phys") / "run"
    train(synthetic_dataset, "data", out=out, architecture="physics", model_config=PhysicsConfig(hidden=8),
          progress=False, train_config=FAST)
    return out


# -- the features ---------------------------------------------------------------------------------
def test_features_measure_a_known_deficit_and_lag():
    v_ref, depth, t0, k = 0.08, 0.01, 5, 10  # a 10 mm/s dip over samples 5..14, then back to v_ref
    v = torch.full((1, 60), v_ref, dtype=torch.float64)
    v[0, t0:t0 + k] -= depth
    e = deficit_mps(v, v_ref)
    assert torch.allclose(e[0, t0:t0 + k], torch.full((k,), depth, dtype=torch.float64))
    assert float(e[0, :t0].abs().max()) == 0.0 and float(e[0, t0 + k:].abs().max()) == 0.0
    lag = position_lag_m(e)
    assert float(lag[0, -1]) == pytest.approx(depth * k * 0.01)  # 1 mm: what mu m g / K_p would hold
    assert float(lag[0, t0 + 4]) == pytest.approx(depth * 5 * 0.01)
    stats = log_stats(e, lag, 60, 3).exp()[0]  # dip bins (mm/s) over 3..5, 6..11, 12..19, 20..29; lag (mm)
    assert stats[0] == pytest.approx(10.0 / 3)  # sample 5 of 3..5 in the dip
    assert stats[1] == pytest.approx(10.0) and stats[2] == pytest.approx(10.0 * 3 / 8)
    assert stats[3] == pytest.approx(0.2)  # no dip there: floored, not log(0)
    assert stats[4] == pytest.approx(1.0) and stats[5] == pytest.approx(1.0)


def test_reference_speed_comes_from_the_command_and_the_training_windows():
    feats = PhysicsFeatures(PhysicsConfig(commanded_speed_mps=0.08))
    v = torch.full((50, 60), 0.0784)
    feats.fit(v, torch.ones(50), torch.full((50,), 0.3))
    assert float(feats.speed_ratio) == pytest.approx(0.98)
    assert float(feats.v_ref_mps()) == pytest.approx(0.0784)
    with pytest.raises(InputError, match="non-empty subset"):
        PhysicsFeatures(PhysicsConfig(features=("deficit", "jerk")))


def test_linear_physics_heads_extrapolate_where_clipping_cannot(physics_run, synthetic_dataset):
    """Trained on the seen box only, the physics model's heavy-object mass beats the clip-to-range oracle."""
    est = Estimator.load(physics_run)
    ws = load_windows(synthetic_dataset)
    mass_kg, mu = ws.labels()
    pred_m, pred_mu = est.estimate_windows(ws.batch.velocity_mps.numpy())
    heavy = (ws.domain == "ood_m") & (ws.split == "test")
    assert nrmse(pred_m[heavy], mass_kg[heavy], 2.8) < 0.7 * nrmse(np.clip(mass_kg[heavy], 0.2, 2.0), mass_kg[heavy], 2.8)
    assert float(np.mean(pred_m[heavy])) > 2.0  # it leaves the training range
    slippery = (ws.domain == "ood_mu") & (ws.split == "test")
    assert nrmse(pred_mu[slippery], mu[slippery], 0.55) < nrmse(np.clip(mu[slippery], 0.15, 0.5), mu[slippery], 0.55)
    seen = (ws.domain == "seen") & (ws.split == "test")
    assert nrmse(pred_m[seen], mass_kg[seen], 2.8) < 0.06


def test_default_output_keeps_mu_physical_far_out_of_domain(synthetic_dataset):
    """The default (bounded) decode cannot return a μ outside (0, 1), however deep the dip; the
    ``physical`` decode, μ = F / (m g), can: that is why bounded became the default."""
    assert PhysicsConfig().output == "bounded"
    ws = load_windows(synthetic_dataset, split="train", domain="seen")
    v = ws.batch.velocity_mps
    extreme = torch.cat([0.08 - k * (0.08 - v[:20]) for k in (3.0, 6.0, 10.0)])  # dips 3-10x the seen ones
    mus = {}
    for output in ("bounded", "physical"):
        model = PhysicsEstimator(PhysicsConfig(hidden=0, output=output))
        model.fit(v, ws.batch.mass_kg, ws.batch.mu, seed=0)
        mus[output] = model.predict(extreme).mu.numpy()
    assert np.all((mus["bounded"] > 0) & (mus["bounded"] < 1))
    assert np.isfinite(mus["physical"]).all() and (mus["physical"].max() > 1 or mus["physical"].min() < 0)


def test_fit_is_deterministic_and_members_differ(synthetic_dataset):
    ws = load_windows(synthetic_dataset, split="train", domain="seen")
    a, b = PhysicsEstimator(PhysicsConfig(hidden=0)), PhysicsEstimator(PhysicsConfig(hidden=0))
    for m in (a, b):
        m.fit(ws.batch.velocity_mps, ws.batch.mass_kg, ws.batch.mu, seed=3)
    for (name, x), y in zip(a.state_dict().items(), b.state_dict().values()):
        assert torch.equal(x, y), name
    assert not torch.allclose(a.lin_w[0], a.lin_w[1])  # range members leave different rows out
    out = a.predict(ws.batch.velocity_mps)
    assert out.sigma_mass_kg.shape == out.mass_kg.shape and bool((out.sigma_mass_kg > 0).all())
    assert torch.allclose(out.attn_mass.sum(1), torch.ones(ws.n), atol=1e-5)


# -- selection, checkpoints, export -----------------------------------------------------------------
@pytest.mark.parametrize("model", ["transformer", "physics"])
def test_cli_model_selection_round_trips_through_estimate_and_export(model, dataset_folder, tmp_path, capsys):
    run = tmp_path / "run"
    args = ["train", "--dataset", str(dataset_folder), "--loss", "data", "--recipe", "fast", "--epochs", "1",
            "--out", str(run), "--no-progress"]
    assert main(args + ["--model", model]) == 0
    assert json.loads((run / "config.json").read_text())["architecture"] == model
    meta = checkpoint.load_checkpoint(run / "best.pt")
    assert meta["architecture"] == model and meta["run_config"]["architecture"] == model
    assert (run / "intervals.json").is_file()  # calibrated on the val split when training finished
    capsys.readouterr()
    assert main(["estimate", "--run", str(run), str(dataset_folder), "--split", "test", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert all(r["mass_kg_lo"] <= r["mass_kg"] <= r["mass_kg_hi"] and r["mu_lo"] <= r["mu"] <= r["mu_hi"]
               for r in rows)
    share = tmp_path / "share"
    assert main(["export", str(run), "--out", str(share), "--license", "CC-BY-4.0"]) == 0
    index = json.loads((share / "model.json").read_text())
    assert index["architecture"] == model and "intervals.json" in index["sha256"]
    capsys.readouterr()
    assert main(["estimate", "--run", str(share), str(dataset_folder), "--split", "test", "--json"]) == 0
    exported = json.loads(capsys.readouterr().out)
    for key in ("mass_kg", "mu_lo", "mass_kg_hi"):  # same weights, same calibration
        np.testing.assert_allclose([r[key] for r in exported], [r[key] for r in rows], rtol=1e-5)
    expected = PhysicsEstimator if model == "physics" else PhyPushEstimator
    assert isinstance(checkpoint.load_model(share)[0], expected)
    assert main(args + ["--model", "transformer" if model == "physics" else "physics"]) == 2  # not resumable
    assert "different configuration" in capsys.readouterr().err


def test_physics_levers_only_with_the_physics_model(dataset_folder, tmp_path, capsys):
    args = ["train", "--dataset", str(dataset_folder), "--loss", "data", "--epochs", "1", "--out", str(tmp_path / "r"),
            "--no-progress"]
    assert main(args + ["--hidden", "4"]) == 2
    assert "only apply to --model physics" in capsys.readouterr().err
    assert main(args + ["--model", "physics", "--targets", "mass"]) == 2
    assert "estimates both" in capsys.readouterr().err


def test_old_run_without_architecture_loads_as_the_transformer(tmp_path, seen_dataset):
    run = tmp_path / "old"
    run.mkdir()
    model = PhyPushEstimator(TINY)
    payload = checkpoint.weights_payload(model, RunConfig(model=TINY), epoch=0)
    del payload["architecture"]  # as written before architectures had names
    del payload["run_config"]["architecture"]
    checkpoint.atomic_torch_save(payload, run / "best.pt")
    loaded, meta = checkpoint.load_model(run)
    assert isinstance(loaded, PhyPushEstimator) and meta["architecture"] == "transformer"
    assert RunConfig.from_dict(payload["run_config"]).architecture == "transformer"
    window = seen_dataset.frame["velocity_mps"].to_numpy()[0]
    e = Estimator.load(run).estimate(window)
    assert e.mass_kg > 0 and e.mass_kg_lo is None  # no calibration yet: no interval
    raw = torch.load(run / "best.pt", weights_only=True)  # tensors and plain values only
    assert "architecture" not in raw


def test_physics_checkpoint_holds_only_tensors_and_plain_values(physics_run):
    ckpt = torch.load(physics_run / "best.pt", weights_only=True)  # the restricted unpickler accepts it
    assert ckpt["architecture"] == "physics"
    assert all(isinstance(v, torch.Tensor) for v in ckpt["state_dict"].values())
    assert {"features.speed_ratio", "lin_w", "label_box"} <= set(ckpt["state_dict"])
