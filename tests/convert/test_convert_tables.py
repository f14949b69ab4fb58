"""Pushes → Arrow tables, from PushRecord objects built in memory."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pyarrow as pa
import pytest

from phypush_data.convert import synthetic
from phypush_data.convert.config import ConvertConfig, Smoothing
from phypush_data.convert.tables import SAMPLES_SCHEMA, episode_id, push_tables, windows_table
from phypush_data.window import model_window, trailing_mean
from phypush_data.records import (
    EndEffectorSamples,
    InclineMeasurement,
    Labels,
    MassSource,
    MuSource,
    ObjectTruthSamples,
    PushRecord,
    PushStatus,
    Source,
)

SHA = "ab" * 32


def record(push_id=0, *, source=Source.SIM, status=PushStatus.OK, reason="", **kw) -> PushRecord:
    header, ee, truth, events = synthetic.push(push_id, seed=3, source=source, **kw)
    return PushRecord(header=header, ee=ee, truth=truth, events=tuple(events), complete=True, status=status,
                      failure_reason=reason)


def tables_of(rec, source=Source.SIM, config=ConvertConfig()):
    return push_tables(rec, synthetic.session(source), recording="r.mcap", recording_sha256=SHA, config=config)


def rotate(rec: PushRecord, direction) -> PushRecord:
    """The same push along another horizontal direction."""
    d = np.asarray(direction, dtype=float)
    c, s = d[0], d[1]  # rotate +Y onto d: (x, y) -> (x cos - y sin, ...)
    r = np.array([[s, c, 0.0], [-c, s, 0.0], [0, 0, 1.0]])

    def rot(a):
        return np.asarray(a) @ r.T

    ee = rec.ee
    ee2 = EndEffectorSamples(ee.t_ns, rot(ee.position_m), ee.orientation_xyzw, rot(ee.linear_velocity_mps),
                             ee.angular_velocity_radps, rot(ee.cmd_linear_velocity_mps), ee.cmd_angular_velocity_radps)
    t = rec.truth
    t2 = ObjectTruthSamples(t.t_ns, rot(t.position_m), t.orientation_xyzw, rot(t.linear_velocity_mps),
                            t.angular_velocity_radps, rot(t.com_acceleration_mps2), rot(t.push_force_n),
                            rot(t.friction_force_n), t.normal_force_n, rot(t.net_force_n))
    header = replace(rec.header, direction=tuple(r @ np.array([0.0, 1.0, 0.0])))
    return replace(rec, header=header, ee=ee2, truth=t2)


def test_signals_are_projected_on_the_push_direction():
    rec = record()
    base = tables_of(rec).samples
    turned = tables_of(rotate(rec, (0.6, 0.8, 0.0))).samples
    assert turned.schema == SAMPLES_SCHEMA
    for name in ("v_ee_mps", "v_ee_cmd_mps", "a_ee_mps2", "x_ee_m", "v_obj_mps", "a_obj_mps2", "f_push_n",
                 "f_net_n", "f_fric_n", "f_norm_n"):
        np.testing.assert_allclose(turned[name].to_numpy(), base[name].to_numpy(), atol=1e-12, err_msg=name)
    t = rec.truth
    np.testing.assert_allclose(base["f_fric_n"].to_numpy(), np.linalg.norm(t.friction_force_n, axis=1))
    np.testing.assert_allclose(base["f_net_n"].to_numpy(), rec.header.labels.mass_kg * base["a_obj_mps2"].to_numpy())
    np.testing.assert_allclose(base["t_s"].to_numpy()[:3], [0.0, 0.01, 0.02])


def test_masks_follow_the_thresholds():
    s = tables_of(record()).samples
    a = s["a_obj_mps2"].to_numpy()
    v = s["v_ee_mps"].to_numpy()
    np.testing.assert_array_equal(s["mask_newton"].to_numpy(zero_copy_only=False), np.abs(a) > 0.3)
    np.testing.assert_array_equal(s["mask_coulomb"].to_numpy(zero_copy_only=False), np.abs(v) > 0.01)


def test_window_is_cut_at_contact_minus_pre_contact():
    pt = tables_of(record(contact_index=40))
    ep, w = pt.episode, pt.window
    assert ep["valid"] and ep["invalid_reason"] is None
    assert ep["contact_event_index"] == 40 and ep["window_start"] == ep["contact_index"] - 3
    v = pt.samples["v_ee_mps"].to_numpy()
    lo = ep["window_start"]  # the one preprocessing: a 3-sample trailing mean, for simulated pushes too
    np.testing.assert_allclose(w["velocity_mps"], trailing_mean(v[: lo + 60], 3)[lo:], rtol=0, atol=1e-15)
    assert ep["smoothing"] == "trailing_mean_3"
    a = pt.samples["a_ee_mps2"].to_numpy()
    assert a[ep["contact_index"]] == a[30:51].min()


def test_real_push_has_null_truth_and_smoothed_window():
    rec = record(source=Source.REAL, n_samples=700, contact_index=375, noise_mps=0.002)
    pt = tables_of(rec, Source.REAL, ConvertConfig(smoothing=Smoothing(sim_samples=1, real_samples=3)))
    s = pt.samples
    assert s["f_push_n"].null_count == len(s) and s["mask_newton"].null_count == len(s)
    assert pt.window["a_obj_mps2"] is None and pt.episode["smoothing"] == "trailing_mean_3"
    start = pt.episode["window_start"]
    v = s["v_ee_mps"].to_numpy()
    np.testing.assert_allclose(pt.window["velocity_mps"], trailing_mean(v, 3)[start: start + 60])
    table = windows_table([pt.window], 60)
    assert table["a_obj_mps2"].null_count == 1 and table["velocity_mps"].null_count == 0


def test_failed_and_windowless_pushes_are_invalid_with_a_reason():
    failed = tables_of(record(status=PushStatus.FAILED, reason="box_tipped"))
    assert not failed.episode["valid"] and failed.window is None
    assert failed.episode["invalid_reason"] == "push_failed: box_tipped"
    late = tables_of(record(contact_index=140))  # window [137, 197) does not fit in 150 samples
    assert not late.episode["valid"] and late.episode["invalid_reason"].startswith("window_out_of_range")


def test_truth_on_other_times_is_aligned_and_flagged():
    rec = record()
    t = rec.truth
    keep = np.arange(len(t)) % 2 == 0
    half = ObjectTruthSamples(*(np.asarray(getattr(t, f))[keep] for f in (
        "t_ns", "position_m", "orientation_xyzw", "linear_velocity_mps", "angular_velocity_radps",
        "com_acceleration_mps2", "push_force_n", "friction_force_n", "normal_force_n", "net_force_n")))
    pt = tables_of(replace(rec, truth=half))
    s = pt.samples
    assert s["v_obj_mps"].null_count == len(s) // 2
    assert "truth_misaligned" in pt.episode["quality_flags"]
    np.testing.assert_allclose(s["f_norm_n"].to_numpy(zero_copy_only=False)[::2], half.normal_force_n)


def test_incline_label_is_checked_against_its_measurement():
    rec = record()
    from phypush_data.real.incline import incline_labels

    m = InclineMeasurement(33.0, 1.07, (0.91, 0.93, 0.90))
    good = incline_labels(m, mass_kg=0.5)
    assert good.mu_source is MuSource.INCLINE
    pt = tables_of(replace(rec, header=replace(rec.header, labels=good)))
    assert pt.episode["mu_source"] == "incline" and pt.episode["mu_incline_times_s"] == [0.91, 0.93, 0.90]
    assert "mu_incline_mismatch" not in pt.episode["quality_flags"]
    wrong = Labels(0.5, MassSource.SCALE, 0.2, MuSource.INCLINE, incline=m)
    pt = tables_of(replace(rec, header=replace(rec.header, labels=wrong)))
    assert "mu_incline_mismatch" in pt.episode["quality_flags"]


def test_unknown_labels_and_repeated_samples():
    rec = record()
    labels = Labels(None, MassSource.UNKNOWN, None, MuSource.UNKNOWN)
    ee = rec.ee
    v = np.asarray(ee.linear_velocity_mps).copy()
    v[1::2] = v[0::2][: len(v[1::2])]  # every other sample repeats the previous one (stale joint states)
    stale = replace(ee, linear_velocity_mps=v)
    pt = tables_of(replace(rec, header=replace(rec.header, labels=labels), ee=stale))
    assert pt.episode["mass_kg"] is None and pt.episode["mu"] is None
    assert "repeated_samples" in pt.episode["quality_flags"]


def test_episode_ids_are_stable_and_unique():
    assert episode_id(SHA, 7) == "abababababababab-000007"
    assert episode_id(SHA, 7) != episode_id(SHA, 8)


@pytest.mark.parametrize("bad", [(0.0, 0.0, 0.0), (np.nan, 1.0, 0.0)])
def test_bad_direction_is_invalid(bad):
    rec = record()
    pt = tables_of(replace(rec, header=replace(rec.header, direction=bad)))
    assert pt.episode["invalid_reason"] == "bad_direction" and pa.types.is_float64(pt.samples.schema.field("v_ee_mps").type)


def test_reference_window_mismatch_is_flagged():
    from phypush_data.records import EventKind, PushEvent

    rec = record(source=Source.REAL, n_samples=700, contact_index=375)
    found = tables_of(rec, Source.REAL).episode["window_start"]
    same = replace(rec, events=(PushEvent(0, EventKind.REFERENCE_WINDOW, sample_index=found, window_length=60),))
    other = replace(rec, events=(PushEvent(0, EventKind.REFERENCE_WINDOW, sample_index=found + 5, window_length=60),))
    assert "window_differs_from_reference" not in tables_of(same, Source.REAL).episode["quality_flags"]
    assert "window_differs_from_reference" in tables_of(other, Source.REAL).episode["quality_flags"]


def test_simulated_and_real_pushes_get_the_same_window_rule():
    """Item 4 of the sim-to-real issue: one preprocessing for every source."""
    sim = tables_of(record(source=Source.SIM, n_samples=700, contact_index=375, noise_mps=0.002), Source.SIM)
    real = tables_of(record(source=Source.REAL, n_samples=700, contact_index=375, noise_mps=0.002), Source.REAL)
    assert sim.episode["smoothing"] == real.episode["smoothing"] == "trailing_mean_3"
    for pt in (sim, real):
        v, lo = pt.samples["v_ee_mps"].to_numpy(), pt.episode["window_start"]
        window, loc = model_window(v, hint_index=pt.episode["contact_event_index"])
        assert loc.start == lo
        np.testing.assert_array_equal(pt.window["velocity_mps"], window)
