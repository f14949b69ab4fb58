"""Data-quality checks of a logged push (pure numpy): they flag, they never repair.

Each check looks at the samples as logged and returns a ``QualityIssue``: a short flag that goes
on the push (``PushWriter.add_quality_flag``), a count and the first offending sample. The data
itself is written unchanged, so whoever reads it can decide what to do with a flagged push.

Why these checks:
- **stale samples**: on one real arm the joint states were refreshed more slowly than the control
  loop ran, so every other sample repeated the previous state or read exactly zero velocity. A
  moving arm's measured state practically never repeats bit for bit, so an exact repeat (or an
  exact zero between moving neighbours) marks a sample that was not really measured.
- **timestamps**: the model assumes a fixed 100 Hz; duplicated, backwards, jittery or missing
  samples silently distort the velocity dip that carries the mass information.
- **velocity out of range / non-finite**: a unit mix-up (mm/s, deg/s) or a driver glitch.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from phypush_data.errors import InputError

# Franka Panda joint speed limits (datasheet), rad/s.
PANDA_MAX_JOINT_SPEED_RADPS = (2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61)

STALE_SAMPLES = "stale_samples"
DUPLICATE_TIMESTAMPS = "duplicate_timestamps"
NON_MONOTONIC_TIME = "non_monotonic_time"
IRREGULAR_TIMESTAMPS = "irregular_timestamps"
MISSING_SAMPLES = "missing_samples"
VELOCITY_OUT_OF_RANGE = "velocity_out_of_range"
NON_FINITE_VALUES = "non_finite_values"


@dataclass(frozen=True)
class GuardConfig:
    """Thresholds of the checks. ``sample_period_ns`` is the nominal period of the loop."""

    sample_period_ns: int = 10_000_000
    jitter_fraction: float = 0.2  # an interval off the period by more than this share is irregular
    irregular_max_fraction: float = 0.05  # ... and more than this share of irregular intervals is flagged
    gap_factor: float = 1.5  # an interval longer than this many periods means samples are missing
    stale_min_samples: int = 3  # this many stale samples in one push raise the flag
    moving_ee_speed_mps: float = 1e-3  # neighbours faster than this count as "moving"
    moving_joint_speed_radps: float = 1e-3
    max_ee_speed_mps: float = 1.0  # the Panda's Cartesian limit is 1.7 m/s; a push never nears 1
    max_joint_speed_radps: tuple[float, ...] = PANDA_MAX_JOINT_SPEED_RADPS

    def __post_init__(self) -> None:
        if self.sample_period_ns <= 0:
            raise InputError(f"sample period must be > 0 ns, got {self.sample_period_ns}")
        if self.gap_factor <= 1.0 or not 0.0 < self.jitter_fraction <= self.gap_factor - 1.0:
            raise InputError("need 0 < jitter_fraction <= gap_factor - 1 and gap_factor > 1")

    @classmethod
    def for_rate(cls, sample_rate_hz: float, **overrides) -> "GuardConfig":
        if not sample_rate_hz > 0:
            raise InputError(f"sample rate must be > 0 Hz, got {sample_rate_hz}")
        return cls(sample_period_ns=int(round(1e9 / sample_rate_hz)), **overrides)


@dataclass(frozen=True)
class QualityIssue:
    flag: str  # the quality flag written on the push
    count: int  # offending samples (or intervals)
    first_index: int  # first offending sample
    message: str  # one human-readable line


def _stale_rows(values: np.ndarray, moving_threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """(repeat, zero) masks: row i equals row i−1 exactly, or is exactly zero between moving
    neighbours. Only rows next to a moving sample count: an arm at rest may legitimately read the
    same value twice (simulation) or exactly zero."""
    n = len(values)
    repeat = np.zeros(n, dtype=bool)
    zero = np.zeros(n, dtype=bool)
    if n < 2:
        return repeat, zero
    speed = np.max(np.abs(values), axis=1)
    moving = speed > moving_threshold
    same = np.all(values[1:] == values[:-1], axis=1)
    # a repeat matters while the arm moves: the previous (real) sample shows the motion
    repeat[1:] = same & moving[:-1]
    if n >= 3:
        exact_zero = np.all(values[1:-1] == 0.0, axis=1)
        zero[1:-1] = exact_zero & moving[:-2] & moving[2:]
    return repeat, zero


def check_stale(config: GuardConfig, *, ee_linear_velocity_mps: np.ndarray | None = None,
                joint_position_rad: np.ndarray | None = None,
                joint_velocity_radps: np.ndarray | None = None) -> QualityIssue | None:
    """Exact repeats or isolated exact zeros of the measured state while the arm moves."""
    stale = None
    parts = []
    for name, values, threshold in (("joint velocity", joint_velocity_radps, config.moving_joint_speed_radps),
                                    ("EE velocity", ee_linear_velocity_mps, config.moving_ee_speed_mps)):
        if values is None:
            continue
        v = np.asarray(values, dtype=np.float64)
        repeat, zero = _stale_rows(v, threshold)
        if joint_position_rad is not None and name == "joint velocity":
            # a stale joint state repeats the position too; a repeat of q alone while q̇ says the
            # arm moves is just as telling
            q = np.asarray(joint_position_rad, dtype=np.float64)
            q_same = np.zeros(len(q), dtype=bool)
            q_same[1:] = np.all(q[1:] == q[:-1], axis=1) & (np.max(np.abs(v[:-1]), axis=1) > threshold)
            repeat |= q_same
        mask = repeat | zero
        if mask.any():
            parts.append(f"{name}: {int(repeat.sum())} exact repeats, {int(zero.sum())} isolated exact zeros")
        stale = mask if stale is None else stale | mask
    if stale is None:
        return None
    count = int(stale.sum())
    if count < config.stale_min_samples:
        return None
    first = int(np.argmax(stale))
    return QualityIssue(STALE_SAMPLES, count, first,
                        f"{count} stale samples while moving, first at sample {first} ({'; '.join(parts)}); "
                        "the state is probably refreshed more slowly than the loop runs")


def check_timestamps(t_ns: np.ndarray, config: GuardConfig) -> list[QualityIssue]:
    """Duplicated, backwards, irregular and missing samples, judged against the nominal period."""
    t = np.asarray(t_ns, dtype=np.int64)
    if len(t) < 2:
        return []
    dt = np.diff(t)
    period = float(config.sample_period_ns)
    issues = []
    dup = dt == 0
    if dup.any():
        issues.append(QualityIssue(DUPLICATE_TIMESTAMPS, int(dup.sum()), int(np.argmax(dup)) + 1,
                                   f"{int(dup.sum())} samples repeat the previous timestamp, first at "
                                   f"sample {int(np.argmax(dup)) + 1}"))
    back = dt < 0
    if back.any():
        issues.append(QualityIssue(NON_MONOTONIC_TIME, int(back.sum()), int(np.argmax(back)) + 1,
                                   f"time goes backwards {int(back.sum())} times, first at sample "
                                   f"{int(np.argmax(back)) + 1}"))
    gap = dt > config.gap_factor * period
    if gap.any():
        missing = int(np.sum(np.round(dt[gap] / period) - 1))
        first = int(np.argmax(gap)) + 1
        issues.append(QualityIssue(MISSING_SAMPLES, max(missing, 1), first,
                                   f"about {max(missing, 1)} samples missing in {int(gap.sum())} gaps, the first "
                                   f"before sample {first} ({dt[gap][0] / 1e6:.1f} ms interval)"))
    irregular = (dt > 0) & ~gap & (np.abs(dt - period) > config.jitter_fraction * period)
    if irregular.sum() > config.irregular_max_fraction * len(dt):
        first = int(np.argmax(irregular)) + 1
        issues.append(QualityIssue(IRREGULAR_TIMESTAMPS, int(irregular.sum()), first,
                                   f"{int(irregular.sum())} of {len(dt)} intervals differ from "
                                   f"{period / 1e6:g} ms by more than {config.jitter_fraction:.0%} "
                                   f"(worst {dt[irregular].max() / 1e6:.2f} / {dt[irregular].min() / 1e6:.2f} ms)"))
    return issues


def check_ranges(config: GuardConfig, *, ee_linear_velocity_mps: np.ndarray | None = None,
                 joint_velocity_radps: np.ndarray | None = None, **other: np.ndarray | None) -> list[QualityIssue]:
    """Non-finite values anywhere; speeds beyond what the arm can do."""
    issues = []
    bad_rows = None
    for values in (ee_linear_velocity_mps, joint_velocity_radps, *other.values()):
        if values is None:
            continue
        a = np.asarray(values, dtype=np.float64)
        rows = ~np.isfinite(a.reshape(len(a), -1)).all(axis=1)
        bad_rows = rows if bad_rows is None else bad_rows | rows
    if bad_rows is not None and bad_rows.any():
        first = int(np.argmax(bad_rows))
        issues.append(QualityIssue(NON_FINITE_VALUES, int(bad_rows.sum()), first,
                                   f"{int(bad_rows.sum())} samples hold NaN or infinite values, first at sample {first}"))
    out = None
    with np.errstate(invalid="ignore"):
        if ee_linear_velocity_mps is not None:
            speed = np.linalg.norm(np.asarray(ee_linear_velocity_mps, dtype=np.float64).reshape(-1, 3), axis=1)
            out = speed > config.max_ee_speed_mps
        if joint_velocity_radps is not None:
            dq = np.abs(np.asarray(joint_velocity_radps, dtype=np.float64))
            limits = np.asarray(config.max_joint_speed_radps, dtype=np.float64)
            if dq.shape[1] == len(limits):
                rows = np.any(dq > limits, axis=1)
                out = rows if out is None else out | rows
    if out is not None and out.any():
        first = int(np.argmax(out))
        issues.append(QualityIssue(VELOCITY_OUT_OF_RANGE, int(out.sum()), first,
                                   f"{int(out.sum())} samples exceed the speed limits (EE {config.max_ee_speed_mps} "
                                   f"m/s, Panda joint limits), first at sample {first}; check units"))
    return issues


def check_push(t_ns: np.ndarray, config: GuardConfig = GuardConfig(), *,
               ee_linear_velocity_mps: np.ndarray | None = None, joint_position_rad: np.ndarray | None = None,
               joint_velocity_radps: np.ndarray | None = None) -> tuple[QualityIssue, ...]:
    """Every check on one push's samples, in a fixed order. Arrays are (n,) / (n, k)."""
    issues: list[QualityIssue] = []
    stale = check_stale(config, ee_linear_velocity_mps=ee_linear_velocity_mps,
                        joint_position_rad=joint_position_rad, joint_velocity_radps=joint_velocity_radps)
    if stale is not None:
        issues.append(stale)
    issues += check_timestamps(t_ns, config)
    issues += check_ranges(config, ee_linear_velocity_mps=ee_linear_velocity_mps,
                           joint_velocity_radps=joint_velocity_radps, joint_position_rad=joint_position_rad)
    return tuple(issues)
