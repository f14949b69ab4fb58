"""``phypush-model estimate``: m and μ of pushes from a velocity file, recordings or a dataset.

The parser lives in ``model.py`` with the other subcommands; this is what it runs.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from phypush_cli.common import fmt
from phypush_data.errors import InputError

PROG = "phypush-model"


def _load_velocity_file(path: Path):
    import numpy as np

    try:
        if path.suffix == ".npy":
            v = np.load(path)
        else:
            v = np.loadtxt(path, delimiter="," if path.suffix == ".csv" else None, ndmin=1)
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read velocities: {exc}", path=path) from exc
    if v.ndim == 2 and 1 in v.shape:
        v = v.ravel()
    if v.ndim != 1:
        raise InputError(f"expected one column of velocities, got shape {v.shape}", path=path)
    return v


def run(a: argparse.Namespace) -> int:
    """Estimate m and μ (with 90 % intervals) for a velocity file, a recording, a folder or a dataset."""
    from phypush_model import data
    from phypush_model.estimate import Estimator, estimate_recordings

    path = Path(a.input)
    if not path.exists():
        raise InputError("no such file or folder", path=path)
    est = Estimator.load(a.run, which=a.which)
    rows: list[dict[str, Any]] = []
    many = path.is_dir()
    if data.is_dataset_folder(path):
        ws = data.load_windows(path, split=a.split, domain=a.domain, window_len=est.window_len)
        out = est.estimate_batch(ws.batch.velocity_mps.numpy())
        mass_kg, mu = ws.labels()
        keys = ("mass_kg", "mass_kg_lo", "mass_kg_hi", "mu", "mu_lo", "mu_hi")
        for i in range(ws.n):  # output rows only; the estimate itself ran in one batch
            rows.append({"episode_id": ws.episode_id[i], "domain": ws.domain[i], "split": ws.split[i],
                         **{k: None if out[k] is None else float(out[k][i]) for k in keys},
                         "true_mass_kg": float(mass_kg[i]), "true_mu": float(mu[i])})
    elif path.is_dir() or path.suffix == ".mcap":
        rows = estimate_recordings(est, path, smoothing_samples=a.smoothing)
        many = many or len(rows) != 1
    else:
        e = est.estimate(_load_velocity_file(path), smoothing_samples=a.smoothing)
        rows.append({"input": str(path), **e.to_dict()})
    rows = [{k: (None if isinstance(v, float) and v != v else v) for k, v in r.items()} for r in rows]
    failed = [r for r in rows if r.get("error")]
    if rows and len(failed) == len(rows):
        raise InputError(f"no push could be estimated ({len(failed)} failed; first: {failed[0]['error']})",
                         path=path)
    if a.json:
        print(json.dumps(rows if many else rows[0]))
    else:
        for r in rows:
            key = r.get("episode_id", r.get("input"))
            if key is None:
                key = f"{r['recording']} push {r['push_id']}" if many else f"push {r['push_id']}"
            if r.get("error"):
                print(f"{key}: skipped: {r['error']}")
                continue
            truth = ""
            if r.get("true_mass_kg") is not None:
                truth = f"  (true {fmt(r['true_mass_kg'])} kg, mu {fmt(r.get('true_mu'))})"
            ranges = ""
            if r.get("mass_kg_lo") is not None:
                ranges = (f" [90 %: {fmt(r['mass_kg_lo'])}-{fmt(r['mass_kg_hi'])} kg, "
                          f"mu {fmt(r['mu_lo'])}-{fmt(r['mu_hi'])}]")
            print(f"{key}: mass {fmt(r['mass_kg'])} kg, mu {fmt(r['mu'])}{ranges}{truth}")
    if failed:
        print(f"{PROG}: {len(failed)} of {len(rows)} pushes could not be estimated", file=sys.stderr)
        return 1
    return 0
