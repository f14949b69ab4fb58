"""The calibration figure: per condition, the real mean ± std against the simulated mean traces.

matplotlib's object API on the Agg canvas (no pyplot), written to a unique temporary file beside
the target and moved into place.
"""
from __future__ import annotations

import math
import os
import secrets
from pathlib import Path
from typing import Sequence

import numpy as np

from phypush_data.calibrate.report import ConditionReport
from phypush_data.calibrate.traces import TraceRule
from phypush_data.errors import InputError

DPI = 110


def draw(start: Sequence[ConditionReport], out_png: str | Path, *, rule: TraceRule = TraceRule(),
         fitted: Sequence[ConditionReport] | None = None, start_label: str = "sim",
         best_mu: Sequence | None = None) -> Path:
    """``best_mu``: ``label_scan.BestMu`` per condition (``calibrate --scan-mu``), drawn in purple."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    n = len(start)
    cols = min(3, n)
    rows = math.ceil(n / cols)
    fig = Figure(figsize=(4.6 * cols, 3.3 * rows), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    t_ms = (np.arange(rule.length) - rule.contact_offset) * rule.dt_s * 1e3
    for k, r in enumerate(start):
        ax = axes[k]
        tr = {key: 1e3 * np.asarray(v) for key, v in r.traces_mps.items()}
        ax.axvspan(t_ms[rule.lead_samples], t_ms[-1], color="0.93", zorder=0)
        ax.fill_between(t_ms, tr["real_mean"] - tr["real_std"], tr["real_mean"] + tr["real_std"],
                        color="tab:red", alpha=0.2, lw=0)
        ax.plot(t_ms, tr["real_mean"], color="tab:red", lw=1.6, label=f"real mean ± std (n={r.n_real})")
        ax.plot(t_ms, tr["sim"], color="tab:blue", lw=1.4,
                label=f"{start_label}: {1e3 * r.rmse_mps:.2f} mm/s, ratio {r.ratio:.2f}")
        for key, style in (("sim_mu_minus", ":"), ("sim_mu_plus", "--")):
            if key in tr:
                ax.plot(t_ms, tr[key], color="tab:blue", lw=0.9, ls=style, alpha=0.8)
        if fitted is not None:
            f = fitted[k]
            ax.plot(t_ms, 1e3 * np.asarray(f.traces_mps["sim"]), color="tab:green", lw=1.4,
                    label=f"sim (fitted): {1e3 * f.rmse_mps:.2f} mm/s, ratio {f.ratio:.2f}")
        if best_mu is not None and len(best_mu[k].trace_mps):
            b = best_mu[k]
            ax.plot(t_ms, 1e3 * np.asarray(b.trace_mps), color="tab:purple", lw=1.2, ls="-.",
                    label=f"sim at its best μ {b.mu_best:.2f}: {1e3 * b.rmse_best_mps:.2f} mm/s")
        ax.set_title(f"{r.name}\n{r.mass_kg:g} kg, μ {r.mu:g}", fontsize=9)
        ax.set_xlabel("time from contact (ms)")
        ax.set_ylabel("EE velocity (mm/s)")
        ax.legend(fontsize=6.5, loc="best")
        ax.grid(alpha=0.3)
    for ax in axes[n:]:
        ax.set_visible(False)
    fig.suptitle("real vs simulated mean trace (grey: model window; blue dotted/dashed: μ − 0.1 / μ + 0.1)",
                 fontsize=10)
    out = Path(out_png)
    tmp = out.with_name(f".{out.name}.{secrets.token_hex(6)}.tmp.png")
    try:
        fig.savefig(tmp, dpi=DPI)
        os.replace(tmp, out)
    except OSError as exc:
        raise InputError(f"cannot write the figure ({exc.strerror or exc})", path=out) from None
    finally:
        tmp.unlink(missing_ok=True)
    return out
