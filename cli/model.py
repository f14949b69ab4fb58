"""``phypush-model``: train, evaluate and run the PhyPush estimator.

Each subcommand parses its arguments, makes one call into ``phypush_model`` and prints the
result (``--json`` for machines). Errors of the toolkit become one line on stderr and exit 2.
"""
from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
from pathlib import Path
from typing import Sequence

from phypush_cli import estimate_cmd, finetune_cmd
from phypush_cli.common import add_command, fmt, non_negative_int, positive_int, run_main
from phypush_data.errors import InputError

PROG = "phypush-model"
EXAMPLES = """examples:
  phypush-model train --dataset data/phypush-sim --loss force --recipe fast --out runs/force
  phypush-model evaluate --dataset data/phypush-sim --run runs/force --baseline morrf --out reports/t1
  phypush-model estimate --run runs/force window.npy
run 'phypush-model COMMAND --help' for each command's options and examples."""

TRAIN_EXAMPLES = """
  phypush-model train --dataset data/phypush-sim --loss force --recipe fast --out runs/force-fast
  phypush-model train --dataset data/phypush-sim --loss force_acc --recipe paper --out runs/force_acc
  phypush-model train --dataset data/phypush-sim --loss force --targets mass --recipe fast --out runs/mass-only
  phypush-model train --dataset data/phypush-sim --loss force --friction-force from_label --out runs/force-published
  phypush-model train --dataset data/phypush-sim --model physics --loss data --recipe fast --out runs/physics
  phypush-model train --dataset data/phypush-sim --model physics --loss data --hidden 0 --output log --out runs/phys-log
  phypush-model train --init runs/force --dataset real_ds --hold-out '0.798 kg' --out runs/force-ft
  phypush-model train --init runs/force --dataset ../shared/real-franka/calibration --leave-one-out --out loco/

models:
  transformer  the paper's physics-guided dual-stream Transformer (default; Table I stays comparable)
  physics      velocity deficit, position lag and their log-ratios into linear heads for mass and friction
               force F = mu m g (+ residual MLP), an ensemble whose members leave parts of the label range
               out (interval width); its levers: --features --output --members --hidden

recipes:
  paper  the published schedule: batch 64, OneCycle peak LR 3e-4, 1000 epochs, dropout 0.1
         (about 9 h on 2 CPU cores)
  fast   CPU budget (about 30 min on 2 cores for ~11k training windows): 80 epochs, batch 256,
         peak LR 6e-4 (sqrt-scaled), no training-time dropout, joint-term annealing scaled to
         the epochs (from epoch 24 over 48)

Running the same command again resumes from RUN/last.pt (a finished run is left as it is). A finished run
also gets RUN/intervals.json: its 90 % intervals calibrated on the val split (see 'phypush-model intervals')."""

EVALUATE_EXAMPLES = """
  phypush-model evaluate --dataset data/phypush-sim --run runs/data --run runs/force \\
      --baseline morrf --baseline analytic --baseline mean --baseline range --out reports/table1
  phypush-model evaluate --dataset data/phypush-sim --run runs/force --run runs/mass-only \\
      --run runs/mu-only --out reports/table2
  phypush-model evaluate --real lab_pushes/ --run runs/force --run runs/data --out reports/real

Writes REPORT/report.json, REPORT/report.md (Table I NRMSE(std) with the fixed 2.8 kg / 0.55
ranges, biases, Table II when single-property runs are given, Table III physics-law R²,
per-mass-bin errors) and one predicted-vs-true scatter PNG per model. MORRF uses privileged
inputs (push force, object velocity) and 'range' is an oracle: the tables mark both."""

ESTIMATE_EXAMPLES = """
  phypush-model estimate --run runs/force window.npy            # one 60-sample window (m/s)
  phypush-model estimate --run runs/force trace.csv --smoothing 3   # a full real-robot push
  phypush-model estimate --run runs/force session.mcap --json   # every push of a recording
  phypush-model estimate --run runs/force data/phypush-sim --split test --json

Each estimate carries its 90 % interval (mass_kg_lo, mass_kg_hi, mu_lo, mu_hi in --json; null when the
run has no intervals.json: 'phypush-model intervals RUN --dataset D' makes one). INPUT is a dataset folder, an MCAP recording, or a .npy/.csv/.txt file of EE velocities along
the push axis at 100 Hz (exactly 60 samples = a model window; more = a full push, cut with
the converter's contact rule)."""

INTERVALS_EXAMPLES = """
  phypush-model intervals runs/force --dataset data/phypush-sim          # an older run: write RUN/intervals.json
  phypush-model intervals runs/physics --dataset data/phypush-sim --alpha 0.05 --json

Split-conformal calibration on the dataset's seen-domain val split: scores |y - y_hat| / sigma, sigma the
model's own uncertainty (physics: ensemble, noise, extrapolation; Transformer: 1). Coverage >= 1 - alpha
holds for windows like the validation ones; evaluate reports it per domain, out of domain included."""

EXPORT_EXAMPLES = """
  phypush-model export runs/force --out share/force-model --license CC-BY-4.0
  phypush-model estimate --run share/force-model push.mcap      # on any machine with phypush"""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__, epilog=EXAMPLES,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(title="commands", metavar="COMMAND")

    t = add_command(sub, "train", help="train a model on a dataset (resumable)",
                    description="Train the estimator on the seen-domain train split; validate on val.",
                    examples=TRAIN_EXAMPLES)
    t.add_argument("--dataset", required=True, help="dataset folder")
    t.add_argument("--model", default="transformer", choices=["transformer", "physics"],
                   help="architecture (default: the paper's Transformer)")
    t.add_argument("--loss", choices=["data", "force", "force_joint", "force_acc"],
                   help="training loss (required, except with --init: fine-tuning uses data)")
    t.add_argument("--recipe", default="paper", choices=["paper", "fast"])
    t.add_argument("--epochs", type=positive_int, help="override the recipe's epochs (annealing scales)")
    t.add_argument("--batch", type=positive_int, help="override the batch size (peak LR scales by sqrt)")
    t.add_argument("--seed", type=int, default=42)
    t.add_argument("--targets", default="both", choices=["both", "mass", "mu"],
                   help="single-property ablation models: mass or mu")
    t.add_argument("--friction-force", default="recorded", choices=["recorded", "from_label"],
                   help="friction force of the Coulomb terms: the simulator's measurement, or "
                        "mu_true*|F_norm| as in the published code")
    g = t.add_argument_group("physics model (--model physics)")
    g.add_argument("--features", nargs="+", choices=["deficit", "lag", "log_stats", "analytic"],
                   help="input features (default: deficit lag log_stats)")
    g.add_argument("--output", choices=["physical", "log", "bounded"],
                   help="output parameterisation (default bounded: mass, and mu through a sigmoid; "
                        "physical: mass and F = mu m g, mu = F / (m g); log: log m, log mu)")
    g.add_argument("--members", type=positive_int, help="ensemble members (default 5)")
    g.add_argument("--hidden", type=non_negative_int, help="residual MLP width per member, 0 = linear heads (default 32)")
    t.add_argument("--device", default="auto", help="auto (CUDA when available), cpu, cuda")
    t.add_argument("--threads", type=non_negative_int, default=0, help="torch CPU threads (0: torch's default)")
    t.add_argument("--out", required=True, help="run folder")
    t.add_argument("--no-progress", action="store_true", help="no progress bar")
    finetune_cmd.add_arguments(t)
    t.add_argument("--json", action="store_true", help="print the result as JSON")
    t.set_defaults(func=_cmd_train)

    e = add_command(sub, "evaluate", help="score runs and baselines on the same windows",
                    description="Evaluate runs and baselines on the test and OOD domains.",
                    examples=EVALUATE_EXAMPLES)
    e.add_argument("--dataset", help="dataset folder (simulated test and OOD domains)")
    e.add_argument("--real", metavar="DIR_OR_DATASET",
                   help="labelled real pushes instead: a dataset, a folder of recordings, or published-layout "
                        "condition folders (ground_truth.csv + iterK_*.csv); scored per condition")
    e.add_argument("--run", action="append", default=[], help="run folder (repeatable)")
    e.add_argument("--baseline", action="append", default=[],
                   choices=["morrf", "analytic", "mean", "range"], help="baseline (repeatable)")
    e.add_argument("--out", required=True, help="report folder")
    e.add_argument("--no-plots", action="store_true", help="skip the scatter PNGs")
    e.add_argument("--json", action="store_true", help="print report.json's models block")
    e.set_defaults(func=_cmd_evaluate)

    s = add_command(sub, "estimate", help="estimate mass and friction of pushes",
                    description="Estimate (m, mu) from the EE velocity of one or more pushes.",
                    examples=ESTIMATE_EXAMPLES)
    s.add_argument("--run", required=True, help="run folder or checkpoint file")
    s.add_argument("input", metavar="RECORDING_OR_DATASET", help="dataset, .mcap, .npy, .csv or .txt")
    s.add_argument("--which", default="best", choices=["best", "final"], help="weights of the run")
    s.add_argument("--smoothing", type=int, default=None,
                   help="trailing-mean samples for a raw trace (default: 3 for real recordings, else 1)")
    s.add_argument("--split", help="dataset input: only this split")
    s.add_argument("--domain", help="dataset input: only this domain")
    s.add_argument("--json", action="store_true", help="print JSON")
    s.set_defaults(func=estimate_cmd.run)

    c = add_command(sub, "intervals", help="calibrate a run's 90 %% intervals on the val split",
                    description="Write RUN/intervals.json: split-conformal calibration of the run's estimates on "
                                "the dataset's validation split, for runs trained before intervals existed.",
                    examples=INTERVALS_EXAMPLES)
    c.add_argument("run", metavar="RUN", help="run folder")
    c.add_argument("--dataset", required=True, help="the dataset the run trained on")
    c.add_argument("--alpha", type=float, default=0.1, help="miscoverage: 0.1 gives 90 %% intervals")
    c.add_argument("--which", default="best", choices=["best", "final"], help="weights of the run")
    c.add_argument("--json", action="store_true", help="print the calibration as JSON")
    c.set_defaults(func=_cmd_intervals)

    x = add_command(sub, "export", help="write a self-describing model folder to share",
                    description="Write the run's weights as safetensors with its model and run config, history "
                                "and metrics as JSON, the training dataset's content id, a licence and a model "
                                "card. `estimate --run FOLDER` and Estimator.load(FOLDER) read it directly; "
                                "loading executes nothing from the files.",
                    examples=EXPORT_EXAMPLES)
    x.add_argument("run", metavar="RUN", help="run folder or checkpoint file")
    x.add_argument("--out", required=True, help="model folder to write")
    x.add_argument("--which", default="best", choices=["best", "final"], help="weights of the run")
    x.add_argument("--license", metavar="SPDX",
                   help="licence of the model (default: the training dataset's, when its folder is here)")
    x.add_argument("--overwrite", action="store_true", help="replace an earlier model folder at --out")
    x.add_argument("--json", action="store_true", help="print JSON")
    x.set_defaults(func=_cmd_export)

    try:  # the end-to-end pipeline command, when this checkout has it
        pipeline = importlib.import_module("phypush_cli.pipeline")
    except ModuleNotFoundError as exc:
        if exc.name != "phypush_cli.pipeline":
            raise
    else:
        pipeline.register(sub)
    return p


def _cmd_train(a: argparse.Namespace) -> int:
    if a.init:
        return finetune_cmd.run(a)
    if a.loss is None:
        raise InputError("--loss is required (or --init RUN to fine-tune a run on real pushes)")
    from phypush_model.config import LossConfig
    from phypush_model.train import train

    result = train(a.dataset, a.loss, out=a.out, recipe_name=a.recipe, targets=a.targets,
                   progress=not a.no_progress, loss_config=LossConfig(friction_force=a.friction_force),
                   train_config=_train_config(a), architecture=a.model, model_config=_physics_config(a))
    summary = {"run_dir": str(result.run_dir), "epochs_done": result.epochs_done,
               "finished": result.finished, "best_epoch": result.best_epoch,
               "best_val": result.best_val, "resumed_from_epoch": result.resumed_from_epoch,
               "wall_s": round(result.wall_s, 1)}
    if a.json:
        print(json.dumps(summary))
    else:
        v = result.best_val
        print(f"{result.run_dir}: {result.epochs_done} epochs, best epoch {result.best_epoch}: "
              f"val NRMSE mass {fmt(v.get('val_nrmse_mass'))}, mu {fmt(v.get('val_nrmse_mu'))} "
              f"({result.wall_s:.0f} s)")
    return 0


def _physics_config(a: argparse.Namespace):
    """The PhysicsConfig of --model physics (None for the Transformer; its levers are refused there)."""
    levers = {k: getattr(a, k) for k in ("features", "output", "members", "hidden") if getattr(a, k) is not None}
    if a.model != "physics":
        if levers:
            raise InputError(f"--{' --'.join(levers)} only apply to --model physics")
        return None
    from phypush_model.config import PhysicsConfig

    if "features" in levers:
        levers["features"] = tuple(dict.fromkeys(levers["features"]))
    return PhysicsConfig(**levers)


def _cmd_intervals(a: argparse.Namespace) -> int:
    from phypush_model.intervals import calibrate_run

    cal = calibrate_run(a.run, a.dataset, alpha=a.alpha, which=a.which)
    if a.json:
        print(json.dumps(cal.to_dict()))
    else:
        cov = cal.val_coverage
        print(f"{a.run}/intervals.json: {100 * (1 - cal.alpha):g} % intervals from {cal.n} validation windows "
              f"({cal.scale} scale): q mass {fmt(cal.q_mass)}, q mu {fmt(cal.q_mu)}; validation coverage "
              f"m {fmt(cov.get('coverage_mass'), 2)}, mu {fmt(cov.get('coverage_mu'), 2)}")
    return 0


def _train_config(a: argparse.Namespace):
    import dataclasses

    from phypush_model.config import recipe

    try:
        tc = recipe(a.recipe, epochs=a.epochs, batch_size=a.batch, seed=a.seed)
    except KeyError as exc:
        raise InputError(str(exc.args[0])) from None
    return dataclasses.replace(tc, device=a.device, num_threads=a.threads)


def _cmd_evaluate(a: argparse.Namespace) -> int:
    from phypush_model.evaluate import evaluate

    if a.real is not None:
        return _cmd_evaluate_real(a)
    if a.dataset is None:
        raise InputError("give --dataset (simulated domains) or --real (labelled real pushes)")
    report = evaluate(a.dataset, a.run, a.baseline, out=a.out, plots=not a.no_plots)
    if a.json:
        print(json.dumps(report["models"]))
        return 0
    print(f"{a.out}/report.md, {a.out}/report.json")
    for name, cells in report["models"].items():
        parts = [f"{d} m {fmt(c['nrmse_mass'])} mu {fmt(c['nrmse_mu'])}"
                 for d, c in cells.items() if d in ("test", "ood")]
        print(f"  {name}: " + "; ".join(parts))
    return 0


def real_dataset(path: Path, scratch: Path) -> Path:
    """A dataset of the labelled real pushes under ``path`` (converted into ``scratch`` when needed)."""
    from phypush_model.data import is_dataset_folder

    if is_dataset_folder(path):
        return path
    if not path.is_dir():
        raise InputError("--real must be a dataset, a folder of recordings or of published-layout folders",
                         path=path)
    from phypush_data.convert import convert

    folders = [path] if (path / "ground_truth.csv").is_file() else sorted(
        p.parent for p in path.glob("*/ground_truth.csv"))
    recordings: Path = path
    if folders:
        from phypush_data.real.franka_csv import import_folders

        recordings = scratch / "recordings"
        import_folders(folders, recordings)
    convert([recordings], scratch / "dataset", workers=1)
    return scratch / "dataset"


def _cmd_evaluate_real(a: argparse.Namespace) -> int:
    import tempfile

    from phypush_model.real_eval import evaluate_real

    with tempfile.TemporaryDirectory(prefix="phypush-real-") as scratch:
        dataset = real_dataset(Path(a.real), Path(scratch))
        report = evaluate_real(dataset, a.run, out=a.out, plots=not a.no_plots)
    if a.json:
        print(json.dumps(report))
        return 0
    print(f"{a.out}/report_real.md, {a.out}/report_real.json")
    for name, m in report["models"].items():
        p, c = m["pooled"], m["mu_correlation"]
        print(f"  {name}: NRMSE m {fmt(p['nrmse_mass'])} mu {fmt(p['nrmse_mu'])} (global ranges); "
              f"mu order {c['pairs_in_order']}/{c['pairs']} pairs")
        for r in m["conditions"]:
            print(f"    {r['key']}: m {fmt(r['mass_kg_mean'])} ({fmt(r['mass_error_pct'], 1)} %), "
                  f"mu {fmt(r['mu_mean'])} (err {fmt(r['mu_error'])})")
    return 0


def _cmd_export(a: argparse.Namespace) -> int:
    from phypush_model.export import export_model

    report = export_model(a.run, a.out, which=a.which, license=a.license, overwrite=a.overwrite)
    if a.json:
        print(json.dumps(report.to_dict()))
    else:
        print(f"{report.out}: model folder from {report.source} (dataset {report.dataset_content_id}, "
              f"licence {report.license}): {', '.join(report.files)}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    # Busy shared CPUs: OpenMP threads spinning while they wait for a descheduled sibling made
    # 2-thread training ~7x slower in our measurements; passive waiting costs nothing when idle.
    # (Read when torch loads, so it only takes effect if torch is not imported yet.)
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    return run_main(PROG, build_parser(), None if argv is None else list(argv))


if __name__ == "__main__":
    sys.exit(main())
