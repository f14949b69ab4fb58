"""The recorded object signals obey the laws the physics losses use: Coulomb in steady sliding,
Newton over the transient, and a table normal force equal to the weight when nothing else pushes
vertically. Both scenes, both contact modes, the corners of the (m, μ) range."""
from __future__ import annotations

import numpy as np
import pytest

from sim_cases import CORNERS, MODE_IDS, MODES, corner_pushes, window

G = 9.81


@pytest.mark.parametrize(("scene", "contact"), MODES, ids=MODE_IDS)
def test_every_corner_push_succeeds_and_holds_its_line(scene, contact):
    for push in corner_pushes(scene, contact):
        assert push.ok, (push.header.labels, push.failure_reason)
        assert 30 <= push.contact_index <= 50  # 30 mm at 0.08 m/s: 0.375 s
        p = push.ee.position_m
        assert np.abs(p[:, 2] - p[0, 2]).max() < 3e-3  # height held within 3 mm
        assert np.abs(p[:, 0] - p[0, 0]).max() < 3e-3  # lateral offset too
        q = push.truth.orientation_xyzw
        tilt_deg = np.degrees(np.arccos(np.clip(1 - 2 * (q[:, 0] ** 2 + q[:, 1] ** 2), -1, 1)))
        assert tilt_deg.max() < 2.0
        assert np.allclose(push.ee.cmd_linear_velocity_mps[:, 1], 0.08)


@pytest.mark.parametrize(("scene", "contact"), MODES, ids=MODE_IDS)
def test_coulomb_friction_in_steady_sliding(scene, contact):
    worst = 0.0
    for push, (m, mu) in zip(corner_pushes(scene, contact), CORNERS):
        _, steady = window(push)
        tr = push.truth
        sliding = np.abs(tr.linear_velocity_mps[steady, 1]) > 0.01
        assert sliding.mean() > 0.9, "the cube must slide in the second half of the window"
        ratio = np.linalg.norm(tr.friction_force_n[steady], axis=1)[sliding] / (mu * tr.normal_force_n[steady][sliding])
        worst = max(worst, float(np.abs(ratio - 1).max()))
        # friction opposes the motion
        assert (tr.friction_force_n[steady, 1][sliding] < 0).all()
    assert worst < 0.02, f"friction / (μ N) off by {worst:.2%}"


@pytest.mark.parametrize(("scene", "contact"), MODES, ids=MODE_IDS)
def test_newton_net_force_is_mass_times_acceleration(scene, contact):
    for push, (m, _) in zip(corner_pushes(scene, contact), CORNERS):
        transient, _ = window(push)
        tr = push.truth
        ma = m * tr.com_acceleration_mps2[transient]
        scale = np.abs(tr.push_force_n[transient]).max()
        assert np.abs(ma[:, 1]).max() > 0.05 * scale, "the transient must actually accelerate the cube"
        rms = np.sqrt(np.mean(np.sum((tr.net_force_n[transient] - ma) ** 2, axis=1)))
        assert rms < 0.02 * scale
        # the parts add up: net = push + table (+ gravity), independently recorded
        if contact.value == "contact":
            parts = tr.push_force_n + tr.friction_force_n + np.column_stack(
                [np.zeros(len(tr)), np.zeros(len(tr)), tr.normal_force_n - m * G])
            assert np.allclose(parts, tr.net_force_n, atol=1e-9)


@pytest.mark.parametrize(("scene", "contact"), MODES, ids=MODE_IDS)
def test_normal_force_is_the_weight_with_a_frictionless_pusher(scene, contact):
    for push, (m, _) in zip(corner_pushes(scene, contact, pusher_mu=0.0), CORNERS):
        assert push.ok
        _, steady = window(push)
        n = push.truth.normal_force_n[steady]
        assert abs(n.mean() / (m * G) - 1) < 0.02


def test_pusher_friction_loads_the_table_differently():
    # with the real pad friction the table normal differs from m g (facts §3: record it, never assume)
    pushes = corner_pushes(MODES[0][0], MODES[0][1])
    deviations = [abs(p.truth.normal_force_n[window(p)[1]].mean() / (m * G) - 1) for p, (m, _) in zip(pushes, CORNERS)]
    assert max(deviations) > 0.01
