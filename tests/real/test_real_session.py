"""LoggingSession: what reaches the file, flags, warnings, failures, and the control-loop contract."""
from __future__ import annotations

import logging
import time
import warnings

import numpy as np
import pytest

from phypush_data.errors import EmptyPushError, InputError, RecordingError
from phypush_data.real.session import DataQualityWarning, LoggingSession, SessionConfig, make_labels
from phypush_data.recording import read_recording
from phypush_data.records import InclineMeasurement, MassSource, MuSource, PushStatus, SessionInfo, Source
from phypush_data.robot.kinematics import panda_kinematics

PERIOD_NS = 10_000_000
Q0 = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785])
INFO = SessionInfo(robot_model="franka_panda", controller="test", sample_rate_hz=100.0, source=Source.REAL)
CMD = (0.0, 0.08, 0.0)


def _joint_states(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    q = Q0 + np.cumsum(0.0004 + 1e-5 * rng.standard_normal((n, 7)), axis=0)
    dq = 0.04 + 1e-3 * rng.standard_normal((n, 7))
    return q, dq


def _log_push(session: LoggingSession, q, dq, t0_ns: int = 0, **start):
    session.start_push("cube15", "wood", mass_kg=start.pop("mass_kg", 0.5), mu=start.pop("mu", 0.34), **start)
    for i in range(len(q)):
        session.log(t0_ns + i * PERIOD_NS, joint_position_rad=q[i], joint_velocity_radps=dq[i],
                    cmd_linear_velocity_mps=CMD)
    return session.end_push()


def test_ee_twist_is_computed_from_joints_with_the_model(tmp_path):
    kin = panda_kinematics()
    q, dq = _joint_states(1500)  # longer than one block: written in two blocks
    with LoggingSession(tmp_path / "s.mcap", INFO, kinematics=kin, config=SessionConfig(block_samples=1000)) as s:
        summary = _log_push(s, q, dq)
    assert summary.n_samples == 1500 and summary.flags == () and summary.status is PushStatus.OK
    rec = read_recording(tmp_path / "s.mcap")
    assert rec.integrity.ok and len(rec.pushes) == 1
    ee = rec.pushes[0].ee
    p, quat, v, w = kin.ee_state(q, dq)
    np.testing.assert_allclose(ee.linear_velocity_mps, v, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ee.angular_velocity_radps, w, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ee.position_m, p, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(ee.joint_velocity_radps, dq)
    np.testing.assert_array_equal(ee.t_ns, np.arange(1500) * PERIOD_NS)
    np.testing.assert_array_equal(ee.cmd_linear_velocity_mps[:, 1], 0.08)


def test_ee_twist_given_by_the_robot_is_kept_and_missing_pose_is_nan(tmp_path):
    rng = np.random.default_rng(3)
    v = np.zeros((200, 3))
    v[:, 1] = 0.08 + 0.002 * rng.standard_normal(200)
    with LoggingSession(tmp_path / "s.mcap", INFO) as s:
        s.start_push("cube15", "wood", mass_kg=0.5)
        for i, row in enumerate(v):
            s.log(i * PERIOD_NS, ee_linear_velocity_mps=row, cmd_linear_velocity_mps=CMD)
        s.end_push()
    push = read_recording(tmp_path / "s.mcap").pushes[0]
    np.testing.assert_array_equal(push.ee.linear_velocity_mps, v)
    assert np.isnan(push.ee.position_m).all() and push.ee.joint_velocity_radps is None
    assert push.header.labels.mu is None and push.header.labels.mu_source is MuSource.UNKNOWN
    assert push.header.labels.mass_source is MassSource.SCALE


def test_stale_samples_are_flagged_on_the_push_and_warned_once(tmp_path, caplog):
    q, dq = _joint_states(700)
    dq[1::2] = 0.0  # the real-arm fault
    with LoggingSession(tmp_path / "s.mcap", INFO, kinematics=panda_kinematics()) as s:
        with pytest.warns(DataQualityWarning, match="stale samples"):
            first = _log_push(s, q, dq)
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # a second warning for the same flag would raise here
            with caplog.at_level(logging.INFO, logger="phypush_data.real.session"):
                second = _log_push(s, q, dq, t0_ns=10**10)
    assert "stale_samples" in first.flags and "stale_samples" in second.flags
    assert any("stale samples" in r.getMessage() for r in caplog.records)
    pushes = read_recording(tmp_path / "s.mcap").pushes
    assert [p.quality_flags for p in pushes] == [("stale_samples",), ("stale_samples",)]
    # flagged, never repaired: the zeros are in the file as logged
    np.testing.assert_array_equal(pushes[0].ee.joint_velocity_radps[1::2], 0.0)


class _SlowKinematics:
    """The Panda model behind a writer that stalls (a slow disk, a loaded machine)."""

    def __init__(self):
        self.model = panda_kinematics()

    def ee_state(self, q, dq):
        time.sleep(0.2)
        return self.model.ee_state(q, dq)


def test_full_queue_drops_and_flags_instead_of_blocking(tmp_path):
    config = SessionConfig(queue_samples=20, block_samples=5)
    q, dq = _joint_states(100)
    with LoggingSession(tmp_path / "s.mcap", INFO, kinematics=_SlowKinematics(), config=config) as s:
        with pytest.warns(DataQualityWarning, match="dropped"):
            summary = _log_push(s, q, dq)
        assert s.stats.worst_log_latency_s < 0.1  # never waited for the stalled writer
    assert summary.n_samples + summary.n_dropped == 100 and summary.n_dropped >= 50
    assert "dropped_samples" in summary.flags
    assert read_recording(tmp_path / "s.mcap").pushes[0].quality_flags[-1] == "dropped_samples"


def test_a_long_push_is_written_in_blocks_without_drops(tmp_path):
    config = SessionConfig(queue_samples=1024, block_samples=64)  # 2000 samples only fit if drained mid-push
    q, dq = _joint_states(2000)
    with LoggingSession(tmp_path / "s.mcap", INFO, kinematics=panda_kinematics(), config=config) as s:
        s.start_push("cube15", "wood", mass_kg=0.5)
        for i in range(len(q)):
            s.log(i * PERIOD_NS, joint_position_rad=q[i], joint_velocity_radps=dq[i], cmd_linear_velocity_mps=CMD)
            if i % 16 == 0:
                time.sleep(0.002)  # a paced loop sleeps between ticks: the writer runs then
        summary = s.end_push()
    assert summary.n_dropped == 0 and summary.n_samples == 2000
    np.testing.assert_array_equal(read_recording(tmp_path / "s.mcap").pushes[0].ee.joint_velocity_radps, dq)


def test_failed_aborted_and_interrupted_pushes(tmp_path):
    q, dq = _joint_states(50)
    path = tmp_path / "s.mcap"
    with pytest.raises(KeyboardInterrupt):
        with LoggingSession(path, INFO, kinematics=panda_kinematics()) as s:
            s.start_push("cube15", "wood", mass_kg=0.5, mu=0.3)
            for i in range(50):
                s.log(i * PERIOD_NS, joint_position_rad=q[i], joint_velocity_radps=dq[i], cmd_linear_velocity_mps=CMD)
            s.end_push(failure_reason="e-stop pressed")
            s.start_push("cube15", "wood", mass_kg=0.5, mu=0.3)
            for i in range(50):
                s.log(10**10 + i * PERIOD_NS, joint_position_rad=q[i], joint_velocity_radps=dq[i],
                      cmd_linear_velocity_mps=CMD)
            s.abort_push("operator abort")
            s.start_push("cube15", "wood", mass_kg=0.5, mu=0.3)
            s.log(2 * 10**10, joint_position_rad=q[0], joint_velocity_radps=dq[0], cmd_linear_velocity_mps=CMD)
            raise KeyboardInterrupt
    rec = read_recording(path)
    assert [(p.header.push_id, p.status, p.failure_reason) for p in rec.pushes] == [
        (0, PushStatus.FAILED, "e-stop pressed")]
    assert rec.integrity.incomplete_push_ids == (1, 2)  # never passed off as good data


def test_misuse_raises_clear_errors(tmp_path):
    q, dq = _joint_states(10)
    with LoggingSession(tmp_path / "s.mcap", INFO) as s:
        with pytest.raises(RecordingError, match="start_push"):
            s.log(0, ee_linear_velocity_mps=CMD, cmd_linear_velocity_mps=CMD)
        s.start_push("cube15", "wood", mass_kg=0.5)
        with pytest.raises(InputError, match="kinematic model"):
            s.log(0, joint_position_rad=q[0], joint_velocity_radps=dq[0], cmd_linear_velocity_mps=CMD)
        with pytest.raises(RecordingError, match="still open"):
            s.start_push("cube15", "wood", mass_kg=0.5)
        with pytest.raises(EmptyPushError):
            s.end_push()
        s.start_push("cube15", "wood", mass_kg=0.5)
        s.log(5 * PERIOD_NS, ee_linear_velocity_mps=CMD, cmd_linear_velocity_mps=CMD)
        s.log(6 * PERIOD_NS, ee_linear_velocity_mps=CMD, cmd_linear_velocity_mps=CMD, ee_position_m=(0, 0, 0))
        with pytest.raises(InputError, match="different set of fields"):
            s.end_push()
        s.start_push("cube15", "wood", mass_kg=0.5)
        s.log(PERIOD_NS, ee_linear_velocity_mps=CMD, cmd_linear_velocity_mps=CMD)
        s.end_push()
        s.start_push("cube15", "wood", mass_kg=0.5)
        s.log(0, ee_linear_velocity_mps=CMD, cmd_linear_velocity_mps=CMD)  # before the previous push ended
        with pytest.raises(RecordingError, match="overlap"):
            s.end_push()
    with pytest.raises(RecordingError, match="overwrite"):
        LoggingSession(tmp_path / "s.mcap", INFO)
    with pytest.raises(InputError, match="unit"):
        with LoggingSession(tmp_path / "t.mcap", INFO) as s:
            s.start_push("cube15", "wood", mass_kg=0.5, direction=(0.0, 2.0, 0.0))


def test_labels_from_an_incline_measurement():
    incline = InclineMeasurement(33.0, 1.07, (0.91, 0.93, 0.90))
    labels = make_labels(0.498, incline=incline)
    from phypush_data.real.incline import mu_from_incline

    assert labels.mu == pytest.approx(mu_from_incline(incline).mu_mean)
    assert labels.mu_source is MuSource.INCLINE and labels.incline == incline
    with pytest.raises(InputError, match="not both"):
        make_labels(0.5, mu=0.3, incline=incline)
    with pytest.raises(InputError, match="positive"):
        make_labels(-1.0)
