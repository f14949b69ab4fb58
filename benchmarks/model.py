"""Benchmark of the PhyPush model on this machine's CPU; prints one JSON object.

    .venv/bin/python benchmarks/model.py [--rounds 5] [--compile] [--train-windows 9321]

Training: samples/s of the ``fast`` recipe's step (its batch and dropout, from ``recipe("fast")``)
against a plain eager step of the same model with the ``paper`` recipe (batch 64, dropout 0.1), both the library's
``optimizer_step`` with the ``force`` loss, measured in alternating rounds in the same process
(the medians are reported, so a busy neighbour hurts both alike). ``--compile`` adds a
torch.compile'd fast step. Epoch times are for ``--train-windows`` training windows.

Inference: one push (a 60-sample window) through ``Estimator`` (hand-fused path,
inference_mode, one thread) and through the plain eager model, median and p99 latency.

Physics model (``--model physics``, skip with ``--no-physics``): a real training run of the physics
estimator (fast recipe, batch 64) on a converted dataset of ``--physics-pushes`` analytic stand-in pushes
(``phypush_data.convert.synthetic``) in a temporary folder: samples/s of its epochs and the whole run's time;
then ``Estimator.estimate`` on one push **with its 90 % interval** (the conformal bounds the run wrote),
median and p99 latency, against the fused Transformer's in the same process.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import time
from pathlib import Path

# Before torch loads OpenMP: spinning waits collapse 2-thread throughput on a busy shared CPU.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np  # noqa: E402
import torch  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from phypush_model.batch import WindowBatch  # noqa: E402
from phypush_model.config import recipe  # noqa: E402
from phypush_model.estimate import Estimator  # noqa: E402
from phypush_model.train import build_training, make_run_config, optimizer_step  # noqa: E402


def _batch(n: int, seed: int = 0) -> WindowBatch:
    """Plausible windows (values do not change the cost)."""
    g = torch.Generator().manual_seed(seed)
    t = torch.arange(60, dtype=torch.float32)
    dip = 0.03 * torch.rand(n, 1, generator=g) * torch.exp(-t / 15) * (t >= 3)
    velocity = 0.08 - dip + 0.001 * torch.randn(n, 60, generator=g)
    mass = 0.2 + 1.8 * torch.rand(n, generator=g)
    mu = 0.15 + 0.35 * torch.rand(n, generator=g)
    a_obj = torch.randn(n, 60, generator=g)
    f_norm = (mass * 9.81)[:, None].expand(n, 60).contiguous()
    f_fric = mu[:, None] * f_norm
    f_net = mass[:, None] * a_obj
    return WindowBatch(velocity, mass, mu, a_obj, velocity.clone(), f_net + f_fric, f_net, f_fric, f_norm)


class _Trainer:
    def __init__(self, recipe_name: str, compile_model: bool = False):
        self.run = make_run_config("force", recipe_name=recipe_name)
        self.batch = _batch(self.run.train.batch_size)
        self.model, self.opt, self.sched = build_training(self.run, steps_per_epoch=10_000)
        self.model.train()
        self.step_model = torch.compile(self.model) if compile_model else self.model
        self.compile_s = None
        if compile_model:
            t = time.perf_counter()
            self.step()
            self.compile_s = time.perf_counter() - t

    def step(self) -> None:
        optimizer_step(self.step_model, self.model, self.opt, self.sched, self.batch, self.run, 0.5)

    def samples_per_s(self, seconds: float) -> float:
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds or n < 2:
            self.step()
            n += 1
        return n * self.run.train.batch_size / (time.perf_counter() - t0)


def bench_training(rounds: int, seconds: float, with_compile: bool) -> dict:
    trainers = {"eager_paper_step": _Trainer("paper"), "fast_recipe_step": _Trainer("fast")}
    if with_compile:
        trainers["fast_recipe_step_compiled"] = _Trainer("fast", compile_model=True)
    for tr in trainers.values():  # warm-up
        tr.samples_per_s(0.5)
    rates: dict[str, list[float]] = {k: [] for k in trainers}
    for _ in range(rounds):
        for name, tr in trainers.items():
            rates[name].append(tr.samples_per_s(seconds))
    out = {}
    for name, tr in trainers.items():
        tc = tr.run.train
        out[name] = {"batch_size": tc.batch_size, "dropout": tr.run.model.dropout,
                     "samples_per_s_median": statistics.median(rates[name]),
                     "samples_per_s_rounds": [round(r, 1) for r in rates[name]],
                     "step_ms_median": 1e3 * tc.batch_size / statistics.median(rates[name])}
        if tr.compile_s is not None:
            out[name]["compile_s"] = tr.compile_s
    base = out["eager_paper_step"]["samples_per_s_median"]
    for name in out:
        out[name]["speedup_vs_eager"] = out[name]["samples_per_s_median"] / base
    return out


def _latency(fn, x, iters: int) -> dict:
    with torch.inference_mode():
        for _ in range(30):
            fn(x)
        ts = []
        for _ in range(iters):
            t = time.perf_counter()
            fn(x)
            ts.append(time.perf_counter() - t)
    ts.sort()
    return {"median_ms": 1e3 * statistics.median(ts), "p99_ms": 1e3 * ts[min(len(ts) - 1, int(0.99 * len(ts)))]}


def bench_inference(iters: int, tmp: Path) -> dict:
    run = make_run_config("force", recipe_name="paper")
    model, _, _ = build_training(run, steps_per_epoch=1)
    model.eval()
    from phypush_model.checkpoint import atomic_torch_save, weights_payload

    path = tmp / "bench-weights.pt"
    atomic_torch_save(weights_payload(model, run, epoch=0), path)
    threads = torch.get_num_threads()
    est = Estimator.load(path)  # fused path, one thread
    x = _batch(1).velocity_mps
    out = {"threads": torch.get_num_threads(), "fused_native_encoder": bool(getattr(est.model, "native", False))}
    fused, eager = [], []
    for _ in range(3):  # alternate blocks
        fused.append(_latency(est.model, x, iters))
        eager.append(_latency(model, x, iters))
    out["estimator_fused"] = {k: statistics.median(r[k] for r in fused) for k in ("median_ms", "p99_ms")}
    out["plain_eager_1_thread"] = {k: statistics.median(r[k] for r in eager) for k in ("median_ms", "p99_ms")}
    torch.set_num_threads(threads)
    out["plain_eager_default_threads"] = _latency(model, x, iters)
    out["plain_eager_default_threads"]["threads"] = threads
    torch.set_num_threads(1)
    window = x[0].numpy()
    out["estimate_call_end_to_end"] = _latency(lambda _: est.estimate(window), x, iters)
    path.unlink(missing_ok=True)
    return out


def bench_physics(n_pushes: int, epochs: int, iters: int, tmp: Path, transformer_latency_ms: float | None) -> dict:
    """Train a physics run on synthetic pushes, then time one push's estimate with its interval."""
    from phypush_data.convert import convert, synthetic
    from phypush_model.train import train

    threads = torch.get_num_threads()
    synthetic.write_recording(tmp / "recordings" / "pushes.mcap", range(n_pushes), seed=5)
    convert([tmp / "recordings"], tmp / "dataset", workers=1)
    t = time.perf_counter()
    train(tmp / "dataset", "data", out=tmp / "physics", architecture="physics", recipe_name="fast", epochs=epochs,
          batch=64, progress=False)
    run_s = time.perf_counter() - t
    history = [json.loads(line) for line in (tmp / "physics" / "history.jsonl").read_text().splitlines()]
    summary = json.loads((tmp / "physics" / "summary.json").read_text())
    n_train = int(summary["train_windows"])
    epoch_s = statistics.median(h["epoch_s"] for h in history if "epoch_s" in h)
    torch.set_num_threads(1)
    est = Estimator.load(tmp / "physics")
    window = _batch(1).velocity_mps[0].numpy().astype(np.float64)
    first = est.estimate(window)
    latency = _latency(lambda _: est.estimate(window), None, iters)
    torch.set_num_threads(threads)
    out = {"pushes": n_pushes, "train_windows": n_train, "epochs": epochs, "run_s": run_s,
           "epoch_s_median": epoch_s, "train_samples_per_s": n_train / epoch_s,
           "steps_per_epoch": summary["steps_per_epoch"], "parameters": summary["parameters"],
           "interval_present": first.mass_kg_lo is not None and first.mu_hi is not None,
           "estimate_with_interval_1_thread": latency}
    if transformer_latency_ms:
        out["latency_ratio_vs_transformer_estimate"] = latency["median_ms"] / transformer_latency_ms
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rounds", type=int, default=5, help="alternating measurement rounds")
    p.add_argument("--seconds", type=float, default=6.0, help="seconds per round and variant")
    p.add_argument("--compile", action="store_true", help="also measure a torch.compile'd fast step")
    p.add_argument("--train-windows", type=int, default=9_321,
                   help="training windows for epoch times (the full-size dataset's train split)")
    p.add_argument("--val-windows", type=int, default=987, help="validation windows for epoch times")
    p.add_argument("--inference-iters", type=int, default=500)
    p.add_argument("--no-physics", action="store_true", help="skip the physics model's section")
    p.add_argument("--physics-pushes", type=int, default=2000, help="synthetic pushes the physics run trains on")
    p.add_argument("--physics-epochs", type=int, default=20)
    a = p.parse_args(argv)
    load_before = os.getloadavg()
    threads_training = torch.get_num_threads()
    train = bench_training(a.rounds, a.seconds, a.compile)
    t = time.perf_counter()
    model = build_training(make_run_config("force", recipe_name="fast"), 1)[0]
    model.predict(_batch(a.val_windows).velocity_mps)
    val_s = time.perf_counter() - t
    epochs = {}
    for name, r in train.items():
        rec = recipe("paper" if name.startswith("eager") else "fast")
        steps = a.train_windows / rec.batch_size
        steps = math.floor(steps) if rec.drop_last else math.ceil(steps)
        train_s = steps * rec.batch_size / r["samples_per_s_median"]
        epochs[name] = {"epoch_s": train_s + val_s / rec.eval_every, "epochs": rec.epochs,
                        "schedule_min": (train_s + val_s / rec.eval_every) * rec.epochs / 60}
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        inference = bench_inference(a.inference_iters, Path(tmp))
    physics = None
    if not a.no_physics:
        with tempfile.TemporaryDirectory() as tmp:
            physics = bench_physics(a.physics_pushes, a.physics_epochs, a.inference_iters, Path(tmp),
                                    inference["estimate_call_end_to_end"]["median_ms"])
    print(json.dumps({
        "cpu_count": os.cpu_count(), "torch": torch.__version__, "torch_threads_training": threads_training,
        "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY"),
        "load_avg_before": load_before, "load_avg_after": os.getloadavg(),
        "training": train, "epoch_time": {**epochs, "train_windows": a.train_windows,
                                          "val_windows": a.val_windows, "val_pass_s": val_s},
        "inference_single_push": inference, "physics_model": physics}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
