"""The Franka backend end to end: ``record real --robot panda --host 127.0.0.1`` through pylibfranka
(libfranka 0.21.3) against the franka-sim 1.1.7 protocol server (robot server version 10), run from
its own cached virtual environment as a separate process — and the state-to-sample mapping against
a prescribed 1 kHz joint motion (a stand-in for pylibfranka's API, no server).

panda-python 1.1.1 cannot be tested this way: it bundles libfranka 0.9.2, whose protocol the server
refuses ("libfranka: incorrect object size").
"""
from __future__ import annotations

import contextlib
import fcntl
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from phypush_cli.data import main as data_main
from phypush_data.errors import RecordingError
from phypush_data.real.backends import PushMotion, record_pushes
from phypush_data.real.session import DataQualityWarning
from phypush_data.recording import read_recording
from phypush_data.records import PushStatus
from phypush_data.robot.kinematics import panda_kinematics

# The simulated scene's push start pose (phypush_data.sim.scene's q_start_rad, rounded).
START_Q = (-0.1692, 0.4179, -0.0494, -2.427, 0.0684, 2.8439, 0.5056)
PANDA_ARGS = ["record", "real", "--robot", "panda", "--host", "127.0.0.1", "--start-q", *map(str, START_Q),
              "--move-speed", "0.5", "--object", "cube15", "--surface", "wood", "--mass", "0.5", "--mu", "0.34"]
LABELS = dict(object_id="cube15", surface_id="wood", mass_kg=0.5, mu=0.34)


@contextlib.contextmanager
def _locked(path: Path):
    """A file lock: pytest-xdist workers share one cached venv and the fixed port 1337."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


@pytest.fixture(scope="session")
def server_venv():
    pytest.importorskip("pylibfranka", reason="pylibfranka is not installed (pip install -e '.[franka]')")
    from phypush_data.real.panda.sim_server import FRANKA_SIM_VERSION, default_venv_dir, ensure_server_venv

    venv = Path(os.environ.get("PHYPUSH_FRANKA_SIM_VENV") or default_venv_dir())
    with _locked(venv.parent / f"{venv.name}.lock"):
        try:
            return ensure_server_venv(venv)
        except (RecordingError, OSError, subprocess.SubprocessError) as exc:
            pytest.skip(f"franka-sim {FRANKA_SIM_VERSION} could not be installed (is the package registry "
                        f"reachable?): {exc}")


@pytest.fixture
def server(server_venv, tmp_path):
    from phypush_data.real.panda.sim_server import FrankaSimServer, port_in_use

    with _locked(server_venv.parent / "franka-sim-port-1337.lock"):
        if port_in_use():
            pytest.skip("port 1337 is taken by another process (an FCI server not started by this test)")
        srv = FrankaSimServer(server_venv, tmp_path / "server").start()
        try:
            yield srv
        finally:
            srv.stop()


def _robot(cls=None, **kw):
    from phypush_data.real.panda import PylibfrankaRobot

    return (cls or PylibfrankaRobot)("127.0.0.1", start_joint_position_rad=START_Q, move_speed_factor=0.5, **kw)


def _rest_speed_radps() -> float:
    """A fresh client's reading of the arm: its fastest joint speed, and whether it stays put."""
    robot = _robot()
    a = robot.read_joint_state()
    time.sleep(0.2)
    b = robot.read_joint_state()
    robot.close()
    assert np.max(np.abs(b.joint_position_rad - a.joint_position_rad)) < 1e-3  # holding still
    return float(np.max(np.abs(a.joint_velocity_radps)))


# -- through the protocol server -----------------------------------------------------------------
def test_cli_records_pushes_through_libfranka_over_localhost(server, tmp_path, capsys):
    rc = data_main([*PANDA_ARGS, "--pushes", "2", "--duration", "1", "--out", str(tmp_path), "--name", "s.mcap",
                    "--yes", "--json"])
    report = json.loads(capsys.readouterr().out)
    # on a heavily loaded host the client can miss a 1 ms state now and then: the guards may then
    # flag the timing (exit 1), never anything else
    timing = {"irregular_timestamps", "missing_samples"}
    assert rc == 0 or (rc == 1 and all(set(p["flags"]) <= timing for p in report["pushes"])), report
    assert [p["samples"] for p in report["pushes"]] == [100, 100] and not report["stopped_early"]
    rec = read_recording(tmp_path / "s.mcap")
    assert rec.integrity.ok and rec.session.settings["backend"] == "pylibfranka"
    for push, reported in zip(rec.pushes, report["pushes"]):
        ee = push.ee
        assert push.status is PushStatus.OK and push.complete
        dt_ms = np.diff(ee.t_ns) / 1e6  # the robot's clock: 10 ms boundaries (a missed state shifts one)
        regular = np.all(np.abs(dt_ms - 10) <= 2) and np.mean(dt_ms == 10) > 0.9
        # a push whose clock was not regular must say so (the load case above), never pass silently
        assert regular or set(reported["flags"]) & timing, (dt_ms, reported)
        np.testing.assert_allclose(ee.joint_position_rad[0], START_Q, atol=0.03)  # moved to the start pose
        np.testing.assert_array_equal(ee.cmd_linear_velocity_mps, np.tile([0.0, 0.08, 0.0], (100, 1)))
        # the server's arm really moved along +Y under the integrated-velocity controller. (The
        # displacement is not compared with ∫J·q̇ dt: franka-sim paces its physics and its state
        # stream to the wall clock in two threads, so on a loaded host the stream's clock runs
        # 15-40 % behind physics time, measured on 2 busy cores; a real FCI has one clock.)
        v = ee.linear_velocity_mps
        assert 0.04 < np.mean(v[50:, 1]) < 0.1 and np.max(np.abs(v[50:, [0, 2]])) < 0.02
        dp = ee.position_m[-1] - ee.position_m[0]
        assert dp[1] > 0.03 and np.max(np.abs(dp[[0, 2]])) < 0.01
    assert rec.pushes[1].ee.t_ns[0] > rec.pushes[0].ee.t_ns[-1]
    assert _rest_speed_radps() < 1e-3


class _TorqueStepRobot:
    """Mixin: at sample ``fault_at`` of push ``fault_push`` send a 10 N·m step on joint 1 — a torque
    discontinuity the server (--enforce-motion-limits) answers with a reflex, as the FCI does."""

    fault_push, fault_at = 1, 30

    def prepare_push(self, target, motion):
        self._push_no = getattr(self, "_push_no", -1) + 1
        self._samples = 0
        super().prepare_push(target, motion)

    def step(self, cmd_twist):
        self._samples += 1
        return super().step(cmd_twist)

    def _torque_command(self, tau):
        if self._push_no == self.fault_push and self._samples >= self.fault_at:
            tau = tau.copy()
            tau[0] += 10.0
        return tau


def test_a_reflex_mid_push_is_a_failed_push_and_the_session_goes_on(server, tmp_path):
    from phypush_data.real.panda import PylibfrankaRobot

    robot = _robot(type("Faulty", (_TorqueStepRobot, PylibfrankaRobot), {}))
    try:
        result = record_pushes(robot, tmp_path / "r.mcap", n_pushes=3, motion=PushMotion(duration_s=0.6), **LABELS)
    finally:
        robot.close()
    assert [p.status for p in result.pushes] == [PushStatus.OK, PushStatus.FAILED, PushStatus.OK]
    assert "controller_torque_discontinuity" in result.pushes[1].failure_reason and not result.stopped_early
    rec = read_recording(tmp_path / "r.mcap")
    assert rec.integrity.ok and [p.status for p in rec.pushes] == [PushStatus.OK, PushStatus.FAILED, PushStatus.OK]
    # kept up to the stop: the step that sent the bad torque (the 30th) or one just after it sees the reflex
    n_kept = len(rec.pushes[1].ee)
    assert 29 <= n_kept <= 31 and f"after {n_kept} samples" in rec.pushes[1].failure_reason
    assert "reflex" in rec.pushes[1].failure_reason
    assert len(rec.pushes[2].ee) == 60

    # an arm that stays in error after the reflex ends the session cleanly, file closed
    stuck = _robot(type("Stuck", (_TorqueStepRobot, PylibfrankaRobot), {"fault_push": 0}))

    def no_recovery():
        raise RecordingError("the arm did not recover from the error: still in reflex mode")

    stuck.recover = no_recovery
    try:
        result = record_pushes(stuck, tmp_path / "s.mcap", n_pushes=3, motion=PushMotion(duration_s=0.6), **LABELS)
    finally:
        stuck.close()
    assert result.stopped_early and "did not recover" in result.stop_reason
    assert [p.status for p in result.pushes] == [PushStatus.FAILED]
    assert read_recording(tmp_path / "s.mcap").integrity.ok


def test_a_lost_connection_keeps_every_complete_push_and_the_file_is_recoverable(server, tmp_path, capsys):
    from phypush_data.real.panda import PylibfrankaRobot

    class ServerDiesInPush2(PylibfrankaRobot):  # killed mid push 2: the client's UDP receive times out
        pushes = samples = 0

        def prepare_push(self, target, motion):
            self.pushes, self.samples = self.pushes + 1, 0
            super().prepare_push(target, motion)

        def step(self, cmd_twist):
            self.samples += 1
            if self.pushes == 3 and self.samples == 20:
                server.kill()
            return super().step(cmd_twist)

    robot = _robot(ServerDiesInPush2)
    path = tmp_path / "l.mcap"
    with pytest.raises(RecordingError, match="lost the connection to the arm at 127.0.0.1"):
        record_pushes(robot, path, n_pushes=4, motion=PushMotion(duration_s=0.5), **LABELS)
    robot.close()
    rec = read_recording(path)
    assert [p.header.push_id for p in rec.pushes] == [0, 1] and all(p.status is PushStatus.OK for p in rec.pushes)
    assert rec.integrity.incomplete_push_ids == (2,) and rec.integrity.summary_present
    fixed = tmp_path / "fixed.mcap"
    assert data_main(["doctor", str(path), "--recover", str(fixed)]) == 0
    rescued = read_recording(fixed)
    assert rescued.integrity.ok and len(rescued.pushes) == 2
    np.testing.assert_array_equal(rescued.pushes[1].ee.linear_velocity_mps, rec.pushes[1].ee.linear_velocity_mps)


def test_ctrl_c_brings_the_arm_to_rest_and_closes_the_file(server, tmp_path):
    path = tmp_path / "c.mcap"
    cmd = [sys.executable, "-c", "import sys; from phypush_cli.data import main; sys.exit(main())",
           *PANDA_ARGS, "--pushes", "3", "--duration", "4", "--out", str(tmp_path), "--name", "c.mcap", "--yes"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        first = proc.stdout.readline()  # "push 0: 200 samples ..." once push 0 is on disk
        assert first.startswith("push 0: 400 samples"), first + proc.stderr.read()
        time.sleep(2.5)  # in push 1: past the short move back to the start pose (0.8 s robot time)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130 and "phypush-data: interrupted" in err and "Traceback" not in err, err
    rec = read_recording(path)  # closed: summary written, every complete push there
    assert rec.integrity.summary_present and [p.header.push_id for p in rec.pushes] == [0]
    assert rec.integrity.incomplete_push_ids == (1,)
    # the interrupted motion was braked and finished by the client (a Move success), not dropped:
    # one torque motion per push (the move to the start pose included), so two
    log = server.log_path.read_text()
    assert log.count("Sent Move success response") == 2 and "kReflexAborted" not in log
    assert _rest_speed_radps() < 1e-3


# -- the mapping from the 1 kHz state stream to samples, against a known motion ---------------------
class _PrescribedArm:
    """pylibfranka's API surface as the backend uses it, over an arm whose joints move at a constant
    velocity w: q(t) = q0 + w·t, the state stream at 1 kHz, cycles listed in ``lost_ms`` missing."""

    def __init__(self, q0, w_radps, lost_ms=()):
        self.q0, self.w, self.lost_ms = np.asarray(q0, float), np.asarray(w_radps, float), set(lost_ms)
        self.t_ms, self.sent = 1000, []  # (t_ms, torque) of every write
        mod = self

        class Control:
            def readOnce(self):
                dt = 1
                mod.t_ms += 1
                while mod.t_ms in mod.lost_ms:
                    mod.t_ms, dt = mod.t_ms + 1, dt + 1
                return mod.state(), SimpleNamespace(to_sec=lambda: dt * 1e-3)

            def writeOnce(self, cmd):
                mod.sent.append((mod.t_ms, np.array(cmd.tau_J)))

        class Robot:
            def __init__(self, host, rt):
                pass

            def set_collision_behavior(self, *a):
                pass

            def start_torque_control(self):
                return Control()

            def read_once(self):
                return mod.state()

        self.Robot, self.RealtimeConfig = Robot, SimpleNamespace(kIgnore=0, kEnforce=1)

    @staticmethod
    def Torques(tau):  # noqa: N802 (pylibfranka's name)
        return SimpleNamespace(tau_J=list(tau), motion_finished=False)

    def q_at(self, t_ms):
        return self.q0 + self.w * (t_ms - 1000) * 1e-3

    def state(self):
        return SimpleNamespace(q=list(self.q_at(self.t_ms)), dq=list(self.w),
                               time=SimpleNamespace(to_sec=lambda t=self.t_ms: t * 1e-3))


def test_samples_are_the_states_at_the_10ms_boundaries_with_j_qdot_and_the_command(tmp_path):
    from phypush_data.real.panda import LibfrankaConfig, PylibfrankaRobot

    kin = panda_kinematics()
    twist = np.array([0.0, 0.08, 0.0, 0.0, 0.0, 0.0])
    q0 = np.asarray(START_Q)
    w = np.linalg.pinv(kin.pose_and_jacobian(q0)[2]) @ twist + 0.01  # about the push, not exactly it
    lost = {1021, 1041, 1042}  # cycles lost on the 2nd and 4th boundaries (1001 + 10 k ms)
    arm = _PrescribedArm(q0, w, lost_ms=lost)
    robot = PylibfrankaRobot("fake", franka_module=arm, config=LibfrankaConfig(max_torque_rate_nm_per_s=1e9))
    # an exactly constant q̇ never comes from a real sensor: the stale-sample guard says so
    with pytest.warns(DataQualityWarning, match="stale samples"):
        result = record_pushes(robot, tmp_path / "m.mcap", n_pushes=1, motion=PushMotion(duration_s=0.3), **LABELS)
    robot.close()
    assert result.pushes[0].flags == ("stale_samples",)
    ee = read_recording(tmp_path / "m.mcap").pushes[0].ee
    t_ms = ee.t_ns // 1_000_000
    # the push starts at the first state read (1001 ms); each sample is the first state at or after
    # its boundary, with its true time: 1022 for the lost 1021, 1043 for 1041; the rest on the grid
    expected_t = 1001 + 10 * np.arange(30)
    expected_t[2], expected_t[4] = 1022, 1043
    np.testing.assert_array_equal(t_ms, expected_t)
    assert result.pushes[0].n_samples == 30
    q_true = np.stack([arm.q_at(t) for t in t_ms])
    np.testing.assert_allclose(ee.joint_position_rad, q_true, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(ee.joint_velocity_radps, np.tile(w, (30, 1)))
    # EE twist = J(q)·w at the boundary states, computed here from the known motion
    jac = np.stack([kin.pose_and_jacobian(q)[2] for q in q_true])
    np.testing.assert_allclose(ee.linear_velocity_mps, (jac @ w)[:, :3], rtol=0, atol=1e-12)
    np.testing.assert_allclose(ee.angular_velocity_radps, (jac @ w)[:, 3:], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(ee.cmd_linear_velocity_mps, np.tile(twist[:3], (30, 1)))
    # torques: the integrated-velocity impedance. q_d starts at q(1001 ms) and integrates
    # q̇_d = J⁺(q_boundary)·twist, refreshed at each boundary sample
    kp, kd = np.array([600, 600, 600, 600, 250, 150, 50.0]), np.array([50, 50, 50, 20, 20, 20, 10.0])
    qd_cmd = {int(t): j.T @ np.linalg.solve(j @ j.T + 1e-6 * np.eye(6), twist)  # J⁺ damped by λ = 1 mm
              for t, j in zip(t_ms, jac)}
    q_d, rate, last_t = arm.q_at(1001), np.zeros(7), 1001
    checked = 0
    for t, tau in arm.sent:
        if t > 1300:
            break  # from the next boundary on: the brake to rest after the push (q̇_d = 0)
        q_d = q_d + rate * (t - last_t) * 1e-3
        last_t = t
        rate = qd_cmd.get(t, rate)  # the boundary tick already runs the new command
        np.testing.assert_allclose(tau, kp * (q_d - arm.q_at(t)) - kd * w, rtol=0, atol=1e-9)
        checked += 1
    assert checked == len(set(range(1001, 1301)) - lost)  # every 1 ms tick of the push was written
