"""Data-quality guards (pure numpy): each fault is caught, clean data raises nothing."""
from __future__ import annotations

import numpy as np
import pytest

from phypush_data.errors import InputError
from phypush_data.real import guards
from phypush_data.real.guards import GuardConfig, check_push

PERIOD_NS = 10_000_000
N = 700


def _clean(seed: int = 0):
    rng = np.random.default_rng(seed)
    t = np.arange(N, dtype=np.int64) * PERIOD_NS
    q = np.cumsum(0.0004 + 1e-5 * rng.standard_normal((N, 7)), axis=0)
    dq = 0.04 + 1e-3 * rng.standard_normal((N, 7))
    v = np.zeros((N, 3))
    v[:, 1] = 0.08 + 0.002 * rng.standard_normal(N)
    return t, q, dq, v


def _flags(t, **arrays) -> list[str]:
    return [issue.flag for issue in check_push(t, GuardConfig(), **arrays)]


def test_clean_push_has_no_issue():
    t, q, dq, v = _clean()
    assert check_push(t, ee_linear_velocity_mps=v, joint_position_rad=q, joint_velocity_radps=dq) == ()


def test_alternating_zero_joint_velocities_are_stale():
    """The real-arm fault: joint states refreshed at half the loop rate → every other q̇ reads 0."""
    t, q, dq, v = _clean()
    dq[1::2] = 0.0
    issues = check_push(t, joint_position_rad=q, joint_velocity_radps=dq)
    assert [i.flag for i in issues] == [guards.STALE_SAMPLES]
    stale = issues[0]
    assert stale.count >= N // 2 - 2 and stale.first_index == 1
    assert "isolated exact zeros" in stale.message


def test_alternating_zero_ee_velocity_alone_is_stale():
    t, _, _, v = _clean()
    v[1::2] = 0.0
    assert _flags(t, ee_linear_velocity_mps=v) == [guards.STALE_SAMPLES]


def test_repeated_states_are_stale():
    t, q, dq, _ = _clean()
    q[1::2], dq[1::2] = q[0::2][: len(q[1::2])], dq[0::2][: len(dq[1::2])]  # each state held for two ticks
    issue = check_push(t, joint_position_rad=q, joint_velocity_radps=dq)[0]
    assert issue.flag == guards.STALE_SAMPLES and "exact repeats" in issue.message


def test_a_few_repeats_and_an_arm_at_rest_are_not_flagged():
    t, q, dq, v = _clean()
    dq[10] = dq[9]  # two isolated coincidences are below stale_min_samples
    dq[20] = 0.0
    dq[600:] = 0.0  # at rest at the end: exact zeros are legitimate there
    q[600:] = q[600]
    assert _flags(t, joint_position_rad=q, joint_velocity_radps=dq) == []


@pytest.mark.parametrize("fault, flag", [
    ("duplicate", guards.DUPLICATE_TIMESTAMPS),
    ("backwards", guards.NON_MONOTONIC_TIME),
    ("gap", guards.MISSING_SAMPLES),
    ("jitter", guards.IRREGULAR_TIMESTAMPS),
])
def test_timestamp_faults(fault, flag):
    t, _, _, v = _clean()
    t = t.copy()
    if fault == "duplicate":
        t[300] = t[299]
    elif fault == "backwards":
        t[300] = t[299] - 1
    elif fault == "gap":
        t[300:] += 3 * PERIOD_NS  # three samples lost
    else:
        t = t + np.random.default_rng(1).integers(-4_000_000, 4_000_000, size=N)
    issues = check_push(t, ee_linear_velocity_mps=v)
    assert flag in [i.flag for i in issues]
    if fault == "gap":
        gap = next(i for i in issues if i.flag == flag)
        assert gap.count == 3 and gap.first_index == 300


def test_small_jitter_is_tolerated():
    t, _, _, v = _clean()
    t = t + np.random.default_rng(2).integers(-1_000_000, 1_000_000, size=N)  # ±1 ms of 10 ms
    assert _flags(t, ee_linear_velocity_mps=v) == []


def test_speeds_out_of_range_and_non_finite():
    t, q, dq, v = _clean()
    v_mm = v * 1000.0  # a unit mix-up: mm/s logged as m/s
    assert _flags(t, ee_linear_velocity_mps=v_mm) == [guards.VELOCITY_OUT_OF_RANGE]
    dq_deg = np.degrees(dq) * 10
    assert guards.VELOCITY_OUT_OF_RANGE in _flags(t, joint_velocity_radps=dq_deg)
    v_nan = v.copy()
    v_nan[5, 1] = np.nan
    assert _flags(t, ee_linear_velocity_mps=v_nan) == [guards.NON_FINITE_VALUES]


def test_config_is_validated_and_follows_the_rate():
    assert GuardConfig.for_rate(1000.0).sample_period_ns == 1_000_000
    with pytest.raises(InputError):
        GuardConfig.for_rate(0.0)
    with pytest.raises(InputError):
        GuardConfig(gap_factor=1.0)
