"""One window rule and one preprocessing, applied identically to real and simulated pushes.

A calibration compares traces, so whatever is done to a real push is done to a simulated one:
the contact is found on the raw velocity by the published robust rule (``convert``'s
``locate_window`` without a CONTACT hint, because a real push has none), the model window is
``[T_min − 3, T_min + 57)``, and the velocity is smoothed by the same trailing mean (3 samples,
the published real-robot preprocessing) on both sides.

A trace keeps ``lead_samples`` samples before the window as well: the pre-contact speed is read
there. The published 100-sample context starts exactly 20 samples before the window, so 20 is the
most that every real push of that layout has.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from phypush_data.window import ContactRule, WindowError, locate_window, trailing_mean

SAMPLE_PERIOD_S = 0.01


@dataclass(frozen=True)
class TraceRule:
    window_samples: int = 60
    pre_contact: int = 3
    lead_samples: int = 20
    smoothing_samples: int = 3
    contact: ContactRule = field(default_factory=ContactRule)
    dt_s: float = SAMPLE_PERIOD_S

    @property
    def length(self) -> int:
        """Samples of a cut trace: the lead plus the model window."""
        return self.lead_samples + self.window_samples

    @property
    def window(self) -> slice:
        """The model window inside a cut trace."""
        return slice(self.lead_samples, self.length)

    @property
    def contact_offset(self) -> int:
        """Index of the contact sample T_min inside a cut trace."""
        return self.lead_samples + self.pre_contact

    def to_dict(self) -> dict:
        return {"window_samples": self.window_samples, "pre_contact": self.pre_contact,
                "lead_samples": self.lead_samples, "smoothing": f"trailing_mean_{self.smoothing_samples}",
                "contact": {"hint": "none (the published robust rule, as for a real push)",
                            **self.contact.to_dict()},
                "dt_s": self.dt_s}


@dataclass(frozen=True)
class Trace:
    values_mps: np.ndarray  # (rule.length,) smoothed velocity: lead, then the model window
    contact_index: int  # T_min in the push's own samples
    start: int  # window start in the push's own samples


def cut_trace(v_mps: np.ndarray, rule: TraceRule = TraceRule()) -> Trace:
    """The rule's trace of one push (raw velocity along the push axis, m/s).

    Raises WindowError when no contact is found or the lead does not fit before the window."""
    v = np.asarray(v_mps, dtype=np.float64)
    loc = locate_window(v, dt_s=rule.dt_s, pre_contact=rule.pre_contact, length=rule.window_samples,
                        rule=rule.contact)
    first = loc.start - rule.lead_samples
    if first < 0:
        raise WindowError("window_out_of_range",
                          f"the window starts at sample {loc.start}: fewer than {rule.lead_samples} samples "
                          "before it for the pre-contact speed")
    lead_ok = v[first:loc.start]
    if not np.isfinite(lead_ok).all():
        raise WindowError("non_finite_velocity", f"non-finite velocity in samples {first}..{loc.start - 1}")
    smooth = trailing_mean(v[:loc.stop], rule.smoothing_samples)
    return Trace(smooth[first:loc.stop], loc.contact_index, loc.start)


def mean_and_std(traces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-sample mean and sample std (ddof 1; zeros for a single trace) of (n, length) traces."""
    x = np.asarray(traces, dtype=np.float64)
    std = x.std(axis=0, ddof=1) if len(x) > 1 else np.zeros(x.shape[1])
    return x.mean(axis=0), std
