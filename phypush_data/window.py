"""The one window and preprocessing rule (pure numpy), for every push and every user.

The converter, the replay, the calibration and the model's ``estimate`` all cut a push with
``model_window``, so real and simulated pushes, training and inference, see the same input.

Contact index T_min = the sample of the most negative end-effector acceleration near the first
pusher contact, found on the raw velocity. With a recorded CONTACT event (simulation) the search
is ``hint ± hint_radius``. Without one (real logs) the published robust rule is used: ignore the
first and last ``edge_samples`` samples (100 of a ~700-sample push; fewer for short pushes), take
the velocity minimum t_v, then the acceleration minimum within ``± velocity_radius`` samples of
t_v. The model window is ``[T_min − pre_contact, T_min − pre_contact + length)``.

Preprocessing: the window's velocity is a trailing mean over ``SMOOTHING_SAMPLES`` (3) samples, the
published real-robot rule, applied to **every** source. Robustness to sensor noise comes from the
data (randomized, noisy simulation), not from filtering only the real side.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from phypush_data.errors import InputError

DEFAULT_WINDOW_LENGTH = 60
DEFAULT_PRE_CONTACT = 3
SMOOTHING_SAMPLES = 3  # trailing mean of the model window's velocity, every source alike


class WindowError(InputError):
    """No valid window in a push; ``reason`` is a short machine-readable code."""

    def __init__(self, reason: str, message: str, **kwargs):
        self.reason = reason
        super().__init__(message, **kwargs)


@dataclass(frozen=True)
class ContactRule:
    """Parameters of the contact search (defaults: the published pipeline's)."""

    edge_samples: int = 100  # excluded at each end of a push without a CONTACT event
    edge_fraction: float = 1 / 7  # ... but never more than this fraction of the push
    velocity_radius: int = 20  # acceleration minimum within ± this of the velocity minimum
    hint_radius: int = 10  # acceleration minimum within ± this of a recorded CONTACT event

    def edge_for(self, n_samples: int) -> int:
        return int(min(self.edge_samples, int(n_samples * self.edge_fraction)))

    def to_dict(self) -> dict:
        return {"edge_samples": self.edge_samples, "edge_fraction": self.edge_fraction,
                "velocity_radius": self.velocity_radius, "hint_radius": self.hint_radius}


@dataclass(frozen=True)
class WindowLocation:
    contact_index: int
    start: int
    stop: int  # exclusive


def backward_difference(v_mps: np.ndarray, dt_s: float) -> np.ndarray:
    """a[i] = (v[i] − v[i−1]) / dt along the last axis; a[0] = 0."""
    v = np.asarray(v_mps, dtype=np.float64)
    a = np.zeros_like(v)
    if v.shape[-1] > 1:
        a[..., 1:] = np.diff(v, axis=-1) / float(dt_s)
    return a


def trailing_mean(values: np.ndarray, samples: int) -> np.ndarray:
    """Trailing moving average over ``samples`` samples (the first ones average what exists).

    ``samples <= 1`` returns the input unchanged (as float64)."""
    x = np.asarray(values, dtype=np.float64)
    if samples <= 1 or x.size == 0:
        return x.copy()
    if not np.isfinite(x).all():
        # keep NaNs local instead of poisoning every later cumulative sum
        out = np.empty_like(x)
        for i in range(len(x)):
            out[i] = x[max(0, i - samples + 1): i + 1].mean()
        return out
    c = np.cumsum(np.concatenate([[0.0], x]))
    n = len(x)
    idx = np.arange(1, n + 1)
    lo = np.maximum(idx - samples, 0)
    return (c[idx] - c[lo]) / (idx - lo)


def find_contact_index(v_mps: np.ndarray, a_mps2: np.ndarray | None = None, *, hint_index: int | None = None,
                       dt_s: float = 0.01, rule: ContactRule = ContactRule()) -> int:
    """Index of the most negative EE acceleration near the first contact (see module doc).

    ``a_mps2`` defaults to the backward difference of ``v_mps``; ``hint_index`` is the sample of a
    recorded CONTACT event. Raises WindowError (reason ``no_contact`` / ``too_few_samples`` /
    ``non_finite_velocity``) when there is no usable contact.
    """
    v = np.asarray(v_mps, dtype=np.float64)
    if v.ndim != 1:
        raise WindowError("bad_shape", f"velocity must be 1-D, got shape {v.shape}")
    n = len(v)
    a = backward_difference(v, dt_s) if a_mps2 is None else np.asarray(a_mps2, dtype=np.float64)
    if a.shape != v.shape:
        raise WindowError("bad_shape", f"acceleration shape {a.shape} differs from velocity shape {v.shape}")
    if n < 3:
        raise WindowError("too_few_samples", f"{n} samples are too few to find a contact")
    if hint_index is not None and hint_index >= 0:
        if hint_index >= n:
            raise WindowError("no_contact", f"CONTACT event at sample {hint_index} is past the last sample {n - 1}")
        lo, hi = max(0, hint_index - rule.hint_radius), min(n, hint_index + rule.hint_radius + 1)
    else:
        edge = rule.edge_for(n)
        inner = v[edge: n - edge]
        if inner.size == 0 or not np.isfinite(inner).any():
            raise WindowError("no_contact", f"no finite velocity between samples {edge} and {n - edge}")
        t_v = edge + int(np.nanargmin(inner))
        lo, hi = max(0, t_v - rule.velocity_radius), min(n, t_v + rule.velocity_radius + 1)
    segment = a[lo:hi]
    if not np.isfinite(segment).any():
        raise WindowError("non_finite_velocity", f"no finite acceleration in samples {lo}..{hi - 1}")
    return lo + int(np.nanargmin(segment))


def window_bounds(contact_index: int, n_samples: int, *, pre_contact: int = DEFAULT_PRE_CONTACT,
                  length: int = DEFAULT_WINDOW_LENGTH) -> tuple[int, int]:
    """``(start, stop)`` of the window, or WindowError ``window_out_of_range``."""
    if length <= 0:
        raise InputError(f"window length must be positive, got {length}")
    start = int(contact_index) - int(pre_contact)
    stop = start + int(length)
    if start < 0 or stop > n_samples:
        raise WindowError("window_out_of_range",
                          f"window [{start}, {stop}) around contact {contact_index} does not fit in "
                          f"{n_samples} samples")
    return start, stop


def extract_window(signal: np.ndarray, contact_index: int, *, pre_contact: int = DEFAULT_PRE_CONTACT,
                   length: int = DEFAULT_WINDOW_LENGTH) -> np.ndarray:
    """The ``length`` samples of ``signal`` (last axis) starting ``pre_contact`` before contact."""
    x = np.asarray(signal)
    start, stop = window_bounds(contact_index, x.shape[-1], pre_contact=pre_contact, length=length)
    return x[..., start:stop]


def locate_window(v_mps: np.ndarray, a_mps2: np.ndarray | None = None, *, hint_index: int | None = None,
                  dt_s: float = 0.01, pre_contact: int = DEFAULT_PRE_CONTACT,
                  length: int = DEFAULT_WINDOW_LENGTH, rule: ContactRule = ContactRule()) -> WindowLocation:
    """Contact + window bounds in one call; the window's velocity must be finite."""
    v = np.asarray(v_mps, dtype=np.float64)
    contact = find_contact_index(v, a_mps2, hint_index=hint_index, dt_s=dt_s, rule=rule)
    start, stop = window_bounds(contact, len(v), pre_contact=pre_contact, length=length)
    if not np.isfinite(v[start:stop]).all():
        raise WindowError("non_finite_window", f"non-finite velocity inside the window [{start}, {stop})")
    return WindowLocation(contact, start, stop)


def smoothed_window(v_mps: np.ndarray, location: WindowLocation, samples: int = SMOOTHING_SAMPLES) -> np.ndarray:
    """The window's velocity after the preprocessing: a trailing mean over ``samples`` samples of
    the raw trace (so the window's first samples average the samples before it, as on the robot)."""
    v = np.asarray(v_mps, dtype=np.float64)
    if samples <= 1:
        return v[location.start:location.stop].copy()
    return trailing_mean(v[:location.stop], samples)[location.start:]


def model_window(v_mps: np.ndarray, a_mps2: np.ndarray | None = None, *, hint_index: int | None = None,
                 dt_s: float = 0.01, pre_contact: int = DEFAULT_PRE_CONTACT, length: int = DEFAULT_WINDOW_LENGTH,
                 rule: ContactRule = ContactRule(), smoothing_samples: int = SMOOTHING_SAMPLES
                 ) -> tuple[np.ndarray, WindowLocation]:
    """(model input, location) of one push: contact on the raw velocity, then the smoothed window."""
    location = locate_window(v_mps, a_mps2, hint_index=hint_index, dt_s=dt_s, pre_contact=pre_contact,
                             length=length, rule=rule)
    return smoothed_window(v_mps, location, smoothing_samples), location
