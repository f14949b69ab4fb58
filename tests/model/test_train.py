"""Training: a tiny run reduces the loss; run-folder files; resume; refusals."""
from __future__ import annotations

import dataclasses
import json

import pytest
import torch

from phypush_data.errors import InputError
from phypush_model.checkpoint import load_checkpoint, load_model
from phypush_model.config import ModelConfig, recipe
from phypush_model.train import make_run_config, train

TINY = ModelConfig(d_model=16, n_heads=2, n_layers=1, d_ff=32, stream_hidden=16, head_hidden=16)


def _tiny_recipe(epochs: int, batch: int = 32, **kw):
    return dataclasses.replace(recipe("fast", epochs=epochs, batch_size=batch), eval_every=1, **kw)


@pytest.mark.parametrize("loss, factor", [("data", 0.7), ("force", 0.9)])
def test_tiny_run_reduces_the_loss(seen_dataset, tmp_path, loss, factor):
    tc = dataclasses.replace(_tiny_recipe(12), peak_lr=3e-3)
    result = train(seen_dataset, loss, out=tmp_path / loss, model_config=TINY, train_config=tc,
                   progress=False)
    assert result.finished and result.epochs_done == 12
    history = [json.loads(line) for line in (tmp_path / loss / "history.jsonl").read_text().splitlines()]
    first, last = history[0]["train_loss"], history[-1]["train_loss"]
    assert last < factor * first, (first, last)
    assert min(h["val_nrmse_mass"] for h in history[1:]) < history[0]["val_nrmse_mass"]
    assert result.best_val["val_nrmse_mass"] < 0.19  # better than predicting the mean (~0.2)


def test_run_folder_contents_and_embedded_config(seen_dataset, tmp_path):
    out = tmp_path / "run"
    train(seen_dataset, "force_acc", out=out, model_config=TINY, train_config=_tiny_recipe(2), progress=False)
    for name in ("config.json", "history.jsonl", "history.csv", "history.png", "last.pt", "best.pt",
                 "final.pt", "summary.json"):
        assert (out / name).is_file(), name
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["loss"]["name"] == "force_acc" and cfg["model"]["d_model"] == 16
    ckpt = load_checkpoint(out / "final.pt")
    assert ckpt["model_config"]["d_model"] == 16 and ckpt["run_config"]["train"]["epochs"] == 2
    model, meta = load_model(out)  # best.pt rebuilt from the file alone
    assert model.cfg == dataclasses.replace(TINY, dropout=0.0) and not model.training  # fast: no dropout
    assert not list(out.glob(".tmp-*"))  # atomic writes leave no temporaries
    header = (out / "history.csv").read_text().splitlines()[0].split(",")
    assert {"epoch", "lr", "gamma", "train_loss", "train_acc", "val_nrmse_mass"} <= set(header)


def test_resume_continues_where_it_stopped(seen_dataset, tmp_path):
    tc = _tiny_recipe(4)
    straight = train(seen_dataset, "force", out=tmp_path / "a", model_config=TINY, train_config=tc,
                     progress=False)
    part = train(seen_dataset, "force", out=tmp_path / "b", model_config=TINY, train_config=tc,
                 progress=False, stop_after_epochs=2)
    assert not part.finished and part.epochs_done == 2 and not (tmp_path / "b" / "final.pt").exists()
    rest = train(seen_dataset, "force", out=tmp_path / "b", model_config=TINY, train_config=tc,
                 progress=False)
    assert rest.finished and rest.resumed_from_epoch == 2 and rest.epochs_done == 4
    a = load_checkpoint(tmp_path / "a" / "final.pt")["state_dict"]
    b = load_checkpoint(tmp_path / "b" / "final.pt")["state_dict"]
    for k in a:  # same data order and RNG stream: the resumed run is the same run
        torch.testing.assert_close(a[k], b[k])
    again = train(seen_dataset, "force", out=tmp_path / "b", model_config=TINY, train_config=tc,
                  progress=False)
    assert again.finished and again.epochs_done == 4  # a finished run stays finished


def test_different_config_in_same_folder_is_refused(seen_dataset, tmp_path):
    train(seen_dataset, "data", out=tmp_path, model_config=TINY, train_config=_tiny_recipe(1), progress=False)
    with pytest.raises(InputError, match="different configuration"):
        train(seen_dataset, "force", out=tmp_path, model_config=TINY, train_config=_tiny_recipe(1),
              progress=False)


def test_physics_loss_needs_forces(real_like_dataset, tmp_path):
    with pytest.raises(InputError, match="forces"):
        train(real_like_dataset, "force", out=tmp_path / "f", model_config=TINY,
              train_config=_tiny_recipe(1), progress=False)
    result = train(real_like_dataset, "data", out=tmp_path / "d", model_config=TINY,
                   train_config=_tiny_recipe(1), progress=False)
    assert result.finished


def test_bad_combinations_are_input_errors():
    with pytest.raises(InputError):
        make_run_config("nope")
    with pytest.raises(InputError):
        make_run_config("force_joint", targets="mass")
    with pytest.raises(InputError):
        make_run_config("force", recipe_name="slow")


def test_recipes():
    paper, fast = recipe("paper"), recipe("fast")
    assert (paper.epochs, paper.batch_size, paper.peak_lr, paper.weight_decay) == (1000, 64, 3e-4, 1e-3)
    assert paper.grad_clip_norm == 1.0 and paper.seed == 42 and paper.dropout is None
    assert fast.batch_size > paper.batch_size and fast.peak_lr > paper.peak_lr and fast.epochs < paper.epochs
    assert recipe("paper", batch_size=256).peak_lr == pytest.approx(6e-4)  # sqrt scaling
    assert make_run_config("force", recipe_name="fast").model.dropout == fast.dropout == 0.0
    assert make_run_config("force", recipe_name="paper").model.dropout == 0.1
    from phypush_model.config import LossConfig

    assert LossConfig().anneal_epochs(fast.epochs) == (round(0.3 * fast.epochs), round(0.6 * fast.epochs))


def test_short_schedules_train_instead_of_dividing_by_zero():
    """A small dataset makes a short schedule (10 steps at pct_start 0.1 was a ZeroDivisionError)."""
    import torch

    from phypush_model.train import one_cycle

    for total in (1, 2, 3, 10, 11, 200):
        opt = torch.optim.AdamW([torch.nn.Parameter(torch.zeros(1))], lr=1e-3)
        sched = one_cycle(opt, 1e-3, total, 0.1)
        lrs = []
        for _ in range(total):
            opt.step()
            lrs.append(opt.param_groups[0]["lr"])
            sched.step()
        assert all(0 < lr <= 1e-3 + 1e-12 for lr in lrs), (total, lrs)
