"""Synthetic folders in the published Franka log layout (our own data; no real log is copied).

A trace: ~700 samples, a quick start from rest to 0.08 m/s, Gaussian noise, a contact dip near
sample 375 that recovers within ~0.3 s; ``a_y`` is the exact backward difference with the
logger's convention a[0] = v[0] / 0.01. The published window is computed here by the rule of
facts §1, written independently of ``phypush_data.window``: ignore the first and last
100 samples, take the velocity minimum t_v, then the acceleration minimum within ±20 samples of
t_v → T_min; INF_START = T_min − 3, CTX_START = INF_START − 20.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

DT_S = 0.01
CRLF = "\r\n"


@dataclass(frozen=True)
class Run:
    iteration: int
    stamp: str
    v: np.ndarray
    a: np.ndarray
    t_min: int
    inf_start: int
    ctx_start: int

    @property
    def prefix(self) -> str:
        return f"iter{self.iteration}_{self.stamp}"


def trace(seed: int, *, n: int = 698, contact: int = 375, dip_mps: float = 0.014,
          noise_mps: float = 0.002) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    k = np.arange(n)
    v = 0.08 * (1.0 - np.exp(-k / 4.0))  # start from rest, as the real arm does
    after = k >= contact
    v[after] -= dip_mps * np.exp(-(k[after] - contact) / 9.0)  # impact, then the controller recovers
    v = v + noise_mps * rng.standard_normal(n)
    a = np.empty(n)
    a[0] = v[0] / DT_S
    a[1:] = (v[1:] - v[:-1]) / DT_S
    return v, a


def published_window(v: np.ndarray, a: np.ndarray) -> tuple[int, int, int]:
    """(T_min, INF_START, CTX_START) by the released pipeline's rule."""
    n = len(v)
    t_v = 100 + int(np.argmin(v[100: n - 100]))
    lo = max(0, t_v - 20)
    t_min = lo + int(np.argmin(a[lo: t_v + 21]))
    return t_min, t_min - 3, t_min - 23


def make_run(iteration: int, *, seed: int | None = None, stamp: str | None = None, **trace_kw) -> Run:
    v, a = trace(seed if seed is not None else iteration, **trace_kw)
    t_min, inf_start, ctx_start = published_window(v, a)
    # runs 30 s apart, as an operator resets the object between pushes (a push lasts ~7 s)
    stamp = stamp or f"20250101-12{iteration // 2:02d}{30 * (iteration % 2):02d}"
    return Run(iteration, stamp, v, a, t_min, inf_start, ctx_start)


def _write(path: Path, rows: list[str]) -> None:
    path.write_bytes((CRLF.join(rows) + CRLF).encode())  # Windows line endings, final line ending


def write_ground_truth(folder: Path, mass: str, mu: str) -> None:
    _write(folder / "ground_truth.csv", ["Parameter,Value", f"M_GT,{mass}", f"MU_GT,{mu}"])


def write_run(folder: Path, run: Run, *, object_id: str, surface: str, full: bool = True) -> None:
    n = len(run.v)
    inf = (run.inf_start, run.inf_start + 60)
    ctx = (run.ctx_start, run.ctx_start + 100)
    if full:
        rows = ["step,v_y,a_y,is_context_region,is_inference_region"]
        for i in range(n):
            rows.append(f"{i},{float(run.v[i])!r},{float(run.a[i])!r},{int(ctx[0] <= i < ctx[1])},{int(inf[0] <= i < inf[1])}")
        _write(folder / f"{run.prefix}_full.csv", rows)
    rows = ["step_local,v_y,a_y,is_inference_region"]
    for j, i in enumerate(range(*ctx)):
        rows.append(f"{j},{float(run.v[i])!r},{float(run.a[i])!r},{int(20 <= j < 80)}")
    _write(folder / f"{run.prefix}_100steps.csv", rows)
    meta = {"RUN_ID": run.iteration, "TIMESTAMP": run.stamp, "OBJECT": object_id, "SURFACE": surface,
            "SMOOTHING_WINDOW": 1, "TOTAL_STEPS": n, "GLOBAL_IMPACT_STEP": run.t_min, "CTX_START_ABS": ctx[0],
            "CTX_END_ABS": ctx[1], "INF_START_ABS": inf[0], "INF_END_ABS": inf[1]}
    _write(folder / f"{run.prefix}_metadata.csv", ["Parameter,Value", *(f"{k},{v}" for k, v in meta.items())])


def make_folder(root: Path, name: str = "toy_cube_0.512_felt_soft", *, mass: str = "0.512", mu: str = "0.3876",
                runs: int = 3, seed0: int = 0, **trace_kw) -> tuple[Path, list[Run]]:
    """A condition folder ``root/name`` with ``runs`` pushes (iter1..iterN)."""
    folder = root / name
    folder.mkdir(parents=True)
    write_ground_truth(folder, mass, mu)
    object_part, _, surface = name.partition(f"_{mass}_")
    made = []
    for k in range(1, runs + 1):
        run = make_run(k, seed=seed0 + k, **trace_kw)
        write_run(folder, run, object_id=f"{object_part}_{mass}", surface=surface or name)
        made.append(run)
    return folder, made
