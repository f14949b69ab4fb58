"""What the real arm does before contact, and how much of the trace gap it explains; prints JSON.

    python benchmarks/approach_ripple.py [--real-dir ../shared/real-franka] [--sines 4]

Three measurements on the real calibration pushes (read where they lie, never copied):
- ``split``: the steady approach of the whole pushes, aligned at their start, split into the part
  every push shares and each push's own noise (``phypush_data.calibrate.noise.approach_ripple``).
- ``extrapolation``: can that shared ripple be carried into the window, where the arm travels
  farther than any approach went? Sines are fitted greedily (1 … ``--sines`` lines, least
  squares, frequencies on a 0.2–20 Hz grid) to the first 60 % of the mean approach and scored
  by R² on the last 40 %.
- ``residuals``: real − sim mean traces (the default profile, as ``calibrate`` scores it) of the
  conditions, in three spans of the cut trace (the lead before the window, the dip = the first 25
  window samples, the rest): the RMS per condition, the mean pairwise correlation between
  conditions, and the RMS of the part all conditions share. A shared ripple makes the residuals
  alike; condition-specific physics makes them differ.

Exit code 0; 3 when the logs are missing.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
from importlib.metadata import version
from pathlib import Path

import numpy as np

from phypush_data.calibrate import CalibrationOptions, calibrate
from phypush_data.calibrate.calibration import prepare, report_dict
from phypush_data.calibrate.conditions import load_conditions
from phypush_data.calibrate.noise import GUARD_SAMPLES, STARTUP_SAMPLES, approach_ripple
from phypush_data.calibrate.traces import TraceRule
from phypush_data.robot import default_profile

REPO = Path(__file__).resolve().parent.parent
DEFAULT_REAL_DIR = REPO.parent / "shared" / "real-franka"
DT_S = 0.01
TRAIN_FRACTION = 0.6
FREQ_GRID_HZ = np.linspace(0.2, 20.0, 991)
DIP_SAMPLES = 25


def _sines(t: np.ndarray, freqs: list[float]) -> np.ndarray:
    cols = [np.ones_like(t)]
    for f in freqs:
        cols += [np.cos(2 * np.pi * f * t), np.sin(2 * np.pi * f * t)]
    return np.column_stack(cols)


def extrapolation(mean_mps: np.ndarray, max_sines: int) -> list[dict]:
    """Greedy sine fits on the first part of the mean approach, R² on the rest."""
    t = np.arange(len(mean_mps)) * DT_S
    cut = int(TRAIN_FRACTION * len(t))
    t_fit, y_fit, t_out, y_out = t[:cut], mean_mps[:cut], t[cut:], mean_mps[cut:]
    freqs: list[float] = []
    rows = []
    for _ in range(max_sines):
        base = _sines(t_fit, freqs)
        resid = y_fit - base @ np.linalg.lstsq(base, y_fit, rcond=None)[0]
        errors = []
        for f in FREQ_GRID_HZ:
            x = _sines(t_fit, [f])[:, 1:]
            errors.append(np.sum((resid - x @ np.linalg.lstsq(x, resid, rcond=None)[0]) ** 2))
        freqs.append(float(FREQ_GRID_HZ[int(np.argmin(errors))]))
        coef = np.linalg.lstsq(_sines(t_fit, freqs), y_fit, rcond=None)[0]
        r2 = lambda x, y: 1.0 - float(np.sum((y - x @ coef) ** 2) / np.sum((y - y.mean()) ** 2))  # noqa: E731
        rows.append({"sines": len(freqs), "freqs_hz": [round(f, 2) for f in freqs],
                     "r2_fitted": r2(_sines(t_fit, freqs), y_fit), "r2_held_out": r2(_sines(t_out, freqs), y_out),
                     "held_out_s": round(len(t_out) * DT_S, 2)})
    return rows


def residual_spans(conditions: list[dict], rule: TraceRule) -> dict:
    names = [c["condition"] for c in conditions]
    r = np.array([np.array(c["traces_mm_s"]["real_mean"]) - np.array(c["traces_mm_s"]["sim"]) for c in conditions])
    w0 = rule.window.start
    spans = {"lead": slice(0, w0), "dip": slice(w0, w0 + DIP_SAMPLES), "rest": slice(w0 + DIP_SAMPLES, rule.length)}
    out = {}
    for name, span in spans.items():
        x = r[:, span]
        corr = np.corrcoef(x)
        common = x.mean(axis=0)
        out[name] = {"rms_mm_s": dict(zip(names, np.sqrt(np.mean(x ** 2, axis=1)).round(3).tolist())),
                     "mean_pairwise_correlation": float(corr[np.triu_indices(len(x), 1)].mean()),
                     "common_rms_mm_s": float(np.sqrt(np.mean(common ** 2)))}
    return out


def run(real_dir: Path, max_sines: int) -> dict:
    rule = TraceRule()
    prepared = prepare(load_conditions([real_dir / "calibration"]), rule, [])
    pairs = [(q, s) for p in prepared for q, s in zip(p.pushes, p.starts)]
    whole = [(q, s) for q, s in pairs if q.whole_push]
    split = approach_ripple(pairs)
    stop = min(s for _, s in whole) - GUARD_SAMPLES
    mean = np.mean([q.velocity_mps[STARTUP_SAMPLES:stop] for q, _ in whole], axis=0)
    report = report_dict(calibrate([real_dir / "calibration"], default_profile(), CalibrationOptions()))
    return {"benchmark": "approach_ripple", "split": split.to_dict() if split else None,
            "extrapolation": extrapolation(1e3 * mean, max_sines),
            "residuals": residual_spans(report["start"]["conditions"], rule),
            "cpu_count": os.cpu_count(),
            "versions": {"python": platform.python_version(), "mujoco": version("mujoco"), "numpy": np.__version__,
                         "phypush": version("phypush")}}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--real-dir", type=Path, default=Path(os.environ.get("PHYPUSH_REAL_FRANKA", DEFAULT_REAL_DIR)))
    parser.add_argument("--sines", type=int, default=4)
    args = parser.parse_args(argv)
    if not (args.real_dir / "calibration").is_dir():
        print(json.dumps({"benchmark": "approach_ripple", "error": f"no real logs at {args.real_dir}"}))
        return 3
    if args.sines < 1:
        print(f"approach_ripple: --sines must be ≥ 1, got {args.sines}", file=sys.stderr)
        return 2
    print(json.dumps(run(args.real_dir, args.sines), indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
