"""Contact detection and window extraction (pure numpy)."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from phypush_data.window import (
    ContactRule,
    WindowError,
    backward_difference,
    extract_window,
    find_contact_index,
    locate_window,
    trailing_mean,
    window_bounds,
)


def dip_trace(n: int = 700, contact: int = 375, depth: float = 0.012, noise: float = 0.0, seed: int = 0,
              ramp: int = 30):
    """A real-log-like velocity: steady 0.08 m/s, a dip after contact, recovery."""
    rng = np.random.default_rng(seed)
    k = np.arange(n) - contact
    after = np.clip(k, 0, None).astype(float)
    dip = depth * 1.6 * (np.exp(-after / 12.0) - np.exp(-after / 1.5))
    v = np.where(k >= 0, 0.08 - dip, 0.08)
    v[:ramp] = np.linspace(0, 0.08, ramp)  # start-up ramp
    v[-ramp:] = np.linspace(0.08, 0, ramp)  # stop
    return v + noise * rng.standard_normal(n)


def test_published_rule_finds_the_impact_of_a_long_push():
    v = dip_trace(noise=0.0005)
    contact = find_contact_index(v)
    a = backward_difference(v, 0.01)
    assert abs(contact - 375) <= 2
    assert a[contact] == a[contact - 20: contact + 21].min()


def test_edges_are_excluded_even_with_large_spikes():
    v = dip_trace()
    v[50] = -1.0  # start-up glitch inside the excluded first 100 samples
    v[650] = -1.0  # stop glitch inside the excluded last 100 samples
    assert abs(find_contact_index(v) - 375) <= 2


def test_explicit_acceleration_is_used_as_given():
    v = dip_trace()
    a = backward_difference(v, 0.01)
    a_logged = a.copy()
    a_logged[0] = v[0] / 0.01  # the real logs' first row convention does not matter
    assert find_contact_index(v, a_logged) == find_contact_index(v, a)


def test_hint_restricts_the_search_to_the_contact_event():
    v = dip_trace(n=150, contact=40)
    v[120] -= 0.05  # a deeper, later dip that the hint must ignore
    assert abs(find_contact_index(v, hint_index=40) - 40) <= 3
    assert find_contact_index(v, hint_index=40, rule=ContactRule(hint_radius=2)) in range(38, 43)


def test_short_push_without_hint_scales_the_edges():
    v = dip_trace(n=150, contact=60, ramp=10)
    assert ContactRule().edge_for(150) == 21
    assert abs(find_contact_index(v) - 60) <= 3


def test_window_is_pre_contact_aligned():
    v = np.arange(200, dtype=float)
    w = extract_window(v, 100, pre_contact=3, length=60)
    assert w[0] == 97 and len(w) == 60 and w[-1] == 156
    assert window_bounds(100, 200) == (97, 157)


@pytest.mark.parametrize("contact,n", [(2, 100), (80, 100)])
def test_window_out_of_range(contact, n):
    with pytest.raises(WindowError) as err:
        window_bounds(contact, n, pre_contact=3, length=60)
    assert err.value.reason == "window_out_of_range"


def test_no_usable_contact_reasons():
    with pytest.raises(WindowError) as err:
        find_contact_index(np.array([0.1, 0.2]))
    assert err.value.reason == "too_few_samples"
    with pytest.raises(WindowError) as err:
        find_contact_index(np.full(100, np.nan))
    assert err.value.reason == "no_contact"
    with pytest.raises(WindowError) as err:
        find_contact_index(np.zeros(100), hint_index=500)
    assert err.value.reason == "no_contact"
    v = dip_trace()
    v[380:390] = np.nan
    with pytest.raises(WindowError) as err:
        locate_window(v, backward_difference(dip_trace(), 0.01))
    assert err.value.reason == "non_finite_window"


def test_trailing_mean_matches_the_definition():
    x = np.array([1.0, 2.0, 4.0, 8.0, 16.0])
    np.testing.assert_allclose(trailing_mean(x, 3), [1.0, 1.5, 7 / 3, 14 / 3, 28 / 3])
    np.testing.assert_array_equal(trailing_mean(x, 1), x)
    y = x.copy()
    y[1] = np.nan
    out = trailing_mean(y, 2)
    assert np.isnan(out[1]) and np.isnan(out[2]) and out[3] == 6.0


@settings(max_examples=60, deadline=None)
@given(n=st.integers(80, 800), contact=st.integers(0, 800), pre=st.integers(0, 10), length=st.integers(2, 70))
def test_window_bounds_property(n, contact, pre, length):
    try:
        start, stop = window_bounds(contact, n, pre_contact=pre, length=length)
    except WindowError:
        assert contact - pre < 0 or contact - pre + length > n
        return
    assert start == contact - pre and stop - start == length and 0 <= start and stop <= n
