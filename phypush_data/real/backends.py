"""Robots behind one interface, and the push that drives any of them through a ``LoggingSession``.

``RobotBackend`` is what a push needs from an arm: a kinematic model, a way to get ready for a
push, and ``step`` — wait for the next control tick, read the joint state, command a twist for
the coming period. Two implementations:

- ``SimRobot``: the simulator's MuJoCo Panda scene (``phypush_data.sim``), stepped one 10 ms tick
  at a time, so a whole logging session — the same ``run_push`` code, the same session API,
  the same guards — runs and is tested without hardware.
- ``PandaPyRobot``: a real Franka Panda through ``panda-py`` (``pip install panda-python``), as in
  the published experiments: ``IntegratedVelocity`` joint impedance, q̇_d = J⁺·v_des every tick.
  Kept thin because it cannot be tested here; ``panda_py`` is imported only when it is created.
- ``phypush_data.real.panda.PylibfrankaRobot``: an FR3 (libfranka ≥ 0.18) through ``pylibfranka``, the
  same controller run in libfranka's 1 kHz torque loop; tested end to end against ``franka-sim``.

A reflex mid-push (``RobotFault``) keeps the push as FAILED and ``record_pushes`` goes on after the
backend's ``recover()``; any other error, or Ctrl-C, leaves the push incomplete and ends the session.

``run_push`` performs the published push (0.08 m/s along base +Y for 7 s at 100 Hz by default).
"""
from __future__ import annotations

import contextlib
import importlib
import json
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Protocol, Sequence

import numpy as np

from phypush_data.errors import InputError, RecordingError
from phypush_data.real.session import CUBE_15CM, LoggingSession, PushSummary, make_labels
from phypush_data.records import InclineMeasurement, MassSource, MuSource, ObjectGeometry, SessionInfo, Source

PUSH_AXIS = np.array([0.0, 1.0, 0.0])  # base +Y, as in the published experiments
MAX_TRAVEL_M = 1.0  # longest push allowed (speed × duration)


class RobotFault(RecordingError):
    """The arm stopped itself mid-push (a reflex or error stop). The push is kept as FAILED, and the
    session goes on if the backend's ``recover()`` clears the error."""


@dataclass(frozen=True)
class PushMotion:
    speed_mps: float = 0.08
    direction: tuple[float, float, float] = (0.0, 1.0, 0.0)
    duration_s: float = 7.0  # contact comes at ~3.75 s on the real set-up; ~700 samples in all
    rate_hz: float = 100.0

    def __post_init__(self) -> None:
        if not (0 < self.speed_mps <= 0.5 and self.duration_s > 0 and self.rate_hz > 0):
            raise InputError(f"push motion needs 0 < speed ≤ 0.5 m/s, duration > 0, rate > 0; got {self}")
        # The arm moves blind for the whole push: cap the travel, not only the speed (the published push
        # travels 0.56 m; a typo in --duration must not drive the arm across the table).
        if self.speed_mps * self.duration_s > MAX_TRAVEL_M:
            raise InputError(f"push would travel {self.speed_mps * self.duration_s:.2f} m "
                             f"(speed × duration); the limit is {MAX_TRAVEL_M} m")

    @property
    def n_ticks(self) -> int:
        return int(round(self.duration_s * self.rate_hz))

    @property
    def twist(self) -> np.ndarray:
        return np.concatenate([self.speed_mps * np.asarray(self.direction, dtype=np.float64), np.zeros(3)])


@dataclass(frozen=True)
class PushTarget:
    """What the robot is told about the next push (a simulator needs the physics, an arm doesn't)."""

    object_id: str
    surface_id: str
    mass_kg: float | None
    mu: float | None


@dataclass(frozen=True)
class RobotState:
    t_ns: int  # when the state was read
    joint_position_rad: np.ndarray  # (7,)
    joint_velocity_radps: np.ndarray  # (7,)


class RobotBackend(Protocol):
    source: Source  # SIM labels carry "simulation" provenance, REAL ones "scale"/"incline"

    @property
    def kinematics(self): ...  # PandaKinematics used to log the EE pose and twist

    def session_info(self) -> SessionInfo: ...

    def prepare_push(self, target: PushTarget, motion: PushMotion) -> None:
        """Bring the arm to the start of a push and start its velocity controller."""

    def step(self, cmd_twist: np.ndarray) -> tuple[RobotState, np.ndarray]:
        """Wait for the next control tick, read the joint state, command ``cmd_twist`` (6,) = [m/s,
        rad/s] for the coming period. Returns the state and the twist actually commanded."""

    def end_motion(self) -> None:
        """Stop the velocity controller (the arm holds still)."""

    def close(self) -> None: ...


def run_push(session: LoggingSession, robot: RobotBackend, *, object_id: str, surface_id: str,
             mass_kg: float | None, mu: float | None = None, incline: InclineMeasurement | None = None,
             motion: PushMotion = PushMotion(), geometry: ObjectGeometry = CUBE_15CM) -> PushSummary:
    """One push: prepare the robot, log every tick through ``session``, return the push summary.
    Any error (or Ctrl-C) mid-push leaves the push incomplete in the file and stops the arm."""
    labels = make_labels(mass_kg, mu=mu, incline=incline)
    if robot.source is Source.SIM:  # the simulator uses exactly these values: their provenance is the simulation
        session.start_push(object_id, surface_id, mass_kg=labels.mass_kg, mu=labels.mu,
                           mass_source=MassSource.SIMULATION, mu_source=MuSource.SIMULATION, geometry=geometry,
                           commanded_speed_mps=motion.speed_mps, direction=motion.direction)
    else:
        session.start_push(object_id, surface_id, mass_kg=labels.mass_kg, mu=None if incline else labels.mu,
                           incline=incline, geometry=geometry, commanded_speed_mps=motion.speed_mps,
                           direction=motion.direction)
    twist = motion.twist
    logged = 0
    try:
        robot.prepare_push(PushTarget(object_id, surface_id, labels.mass_kg, labels.mu), motion)
        for _ in range(motion.n_ticks):
            state, sent = robot.step(twist)
            session.log(state.t_ns, joint_position_rad=state.joint_position_rad,
                        joint_velocity_radps=state.joint_velocity_radps,
                        cmd_linear_velocity_mps=sent[:3], cmd_angular_velocity_radps=sent[3:])
            logged += 1
    except RobotFault as exc:
        robot.end_motion()
        if not logged:  # nothing measured: no push to keep
            session.abort_push(f"{type(exc).__name__}: {exc}")
            raise
        # what was measured up to the stop is real data: kept, but FAILED, so no model trains on it
        return session.end_push(failure_reason=f"robot fault after {logged} samples: {exc}")
    except BaseException as exc:
        session.abort_push(f"{type(exc).__name__}: {exc}")
        robot.end_motion()  # Ctrl-C included: the arm is brought to rest before the error goes on
        raise
    robot.end_motion()
    return session.end_push()


def read_incline_file(path: str | Path) -> InclineMeasurement:
    """An inclined-plane measurement from a small JSON or TOML file:
    ``{"theta_deg": 33, "distance_m": 1.07, "times_s": [0.91, 0.93]}`` (TOML: the same keys)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"cannot read the incline file ({exc.strerror or exc})", path=path) from None
    try:
        data = tomllib.loads(text) if path.suffix.lower() == ".toml" else json.loads(text)
    except (ValueError, tomllib.TOMLDecodeError) as exc:
        raise InputError(f"not valid {'TOML' if path.suffix.lower() == '.toml' else 'JSON'} ({exc})", path=path) from None
    missing = [k for k in ("theta_deg", "distance_m", "times_s") if not isinstance(data, dict) or k not in data]
    if missing:
        raise InputError(f"missing {', '.join(missing)}", path=path, hint="keys: theta_deg, distance_m, times_s")
    try:
        times = data["times_s"] if isinstance(data["times_s"], list) else [data["times_s"]]
        return InclineMeasurement(float(data["theta_deg"]), float(data["distance_m"]), tuple(float(t) for t in times))
    except (TypeError, ValueError):
        raise InputError("theta_deg, distance_m and times_s must be numbers", path=path) from None


@dataclass(frozen=True)
class RecordResult:
    path: Path
    pushes: tuple[PushSummary, ...]
    stopped_early: bool  # the operator declined a push, or the arm could not recover from a fault
    worst_log_latency_s: float
    stop_reason: str = ""  # why the session stopped before n_pushes ("" = the operator or all done)

    def to_dict(self) -> dict:
        return {"path": str(self.path), "pushes": [
            {"push_id": p.push_id, "samples": p.n_samples, "dropped": p.n_dropped, "status": p.status.value,
             "failure_reason": p.failure_reason, "flags": list(p.flags), "issues": [i.message for i in p.issues]}
            for p in self.pushes], "stopped_early": self.stopped_early, "stop_reason": self.stop_reason,
            "worst_log_latency_ms": round(self.worst_log_latency_s * 1e3, 3)}


def record_pushes(robot: RobotBackend, path: str | Path, *, n_pushes: int, object_id: str, surface_id: str,
                  mass_kg: float | None, mu: float | None = None, incline: InclineMeasurement | None = None,
                  motion: PushMotion = PushMotion(), geometry: ObjectGeometry = CUBE_15CM,
                  before_push: Callable[[int], bool] = lambda k: True,
                  after_push: Callable[[PushSummary], None] = lambda s: None) -> RecordResult:
    """A logging session of up to ``n_pushes`` pushes into one new recording. ``before_push(k)``
    returning False ends the session early (an operator's prompt); ``after_push`` sees each summary.
    After a robot fault the backend's ``recover()`` runs; if it fails the session stops cleanly
    (``stop_reason``)."""
    if n_pushes < 1:
        raise InputError(f"the number of pushes must be ≥ 1, got {n_pushes}")
    make_labels(mass_kg, mu=mu, incline=incline)  # fail on bad labels before the arm moves
    summaries = []
    stopped, reason = False, ""
    with LoggingSession(path, robot.session_info(), kinematics=robot.kinematics) as session:
        for k in range(n_pushes):
            if not before_push(k):
                stopped = True
                break
            summary = run_push(session, robot, object_id=object_id, surface_id=surface_id, mass_kg=mass_kg, mu=mu,
                               incline=incline, motion=motion, geometry=geometry)
            summaries.append(summary)
            after_push(summary)
            if summary.failure_reason.startswith("robot fault") and k + 1 < n_pushes:
                try:  # a reflex: clear it and go on; an arm that stays in error ends the session cleanly
                    getattr(robot, "recover", lambda: None)()
                except RecordingError as exc:
                    stopped, reason = True, str(exc)
                    break
        worst = session.stats.worst_log_latency_s
    return RecordResult(Path(path), tuple(summaries), stopped, worst, reason)


# -- simulated Panda -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class SimRobotConfig:
    contact: str = "contact"  # cube contact mode of the scene: "contact" (free cube) or "planar"
    # The cube is moved along the push axis so that contact comes this long after the push starts,
    # as on the real set-up (contact near sample 375): the published window rule ignores the first
    # and last 100 samples, so a contact 0.56 s in (the simulator's own scene) would be missed.
    contact_after_s: float = 3.75
    state_refresh_every: int = 1  # > 1 emulates joint states refreshed slower than the loop (a fault)
    gap_between_pushes_s: float = 1.0  # on the session clock, so pushes never overlap in time

    def __post_init__(self) -> None:
        if self.contact not in ("contact", "planar") or self.state_refresh_every < 1 or self.gap_between_pushes_s < 0:
            raise InputError(f"bad simulated-robot settings {self}: contact is 'contact' or 'planar', "
                             "state_refresh_every ≥ 1, gap_between_pushes_s ≥ 0")


class SimRobot:
    """The simulator's Panda (``phypush_data.sim``) as a robot backend; runs faster than real time."""

    source = Source.SIM

    def __init__(self, config: SimRobotConfig = SimRobotConfig()):
        from phypush_data.robot import controller
        from phypush_data.sim import push, scene  # MuJoCo loads only for this backend

        self.config = config
        self._controller, self._push = controller, push
        self._scene = scene.load_scene(scene.SceneKind.PANDA, scene.ContactMode(config.contact))
        self._gains = controller.CartesianGains()
        self._period_ns = push.SAMPLE_PERIOD_NS
        self._substeps = int(round(push.SAMPLE_PERIOD_S / self._scene.timestep_s))
        self._clock_ns = 0
        self._batch = None
        self._tick = 0
        self._last: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def kinematics(self):
        return self._scene.kinematics

    def session_info(self) -> SessionInfo:
        return SessionInfo(
            robot_model="franka_panda", sample_rate_hz=1e9 / self._period_ns, source=Source.SIM,
            controller="simulated: MuJoCo intvelocity joint impedance (panda-py gains), q̇_d = J⁺·v_des "
                       "at 100 Hz with line-hold feedback",
            notes="Logged through LoggingSession from the SimRobot backend (no object truth channel).",
            settings={"backend": "sim", "scene": f"panda_{self.config.contact}",
                      "contact_after_s": str(self.config.contact_after_s),
                      "state_refresh_every": str(self.config.state_refresh_every)})

    def prepare_push(self, target: PushTarget, motion: PushMotion) -> None:
        if target.mass_kg is None or target.mu is None:
            raise InputError("the simulated robot needs the object's mass and μ (give --mu or --incline)")
        if not np.allclose(motion.direction, PUSH_AXIS):
            raise InputError(f"the simulated scene pushes along base +Y only, got direction {motion.direction}")
        if abs(motion.rate_hz * self._period_ns - 1e9) > 1e-3:
            raise InputError(f"the simulated robot runs at {1e9 / self._period_ns:g} Hz, not {motion.rate_hz:g} Hz")
        scene = self._scene
        batch = scene.new_batch(1, 1)
        scene.apply_labels(batch, np.array([target.mass_kg]), np.array([target.mu]))
        travel_m = motion.speed_mps * (self.config.contact_after_s - self._push.nominal_contact_s(scene, motion.speed_mps))
        if travel_m < 0:
            raise InputError(f"contact_after_s must be ≥ {self._push.nominal_contact_s(scene, motion.speed_mps):.2f} s "
                             "at this speed (the scene's own pusher-cube gap)")
        scene.set_initial_state(batch, motion.speed_mps, np.array([travel_m]), self._gains.damping_m)
        self._batch = batch
        self._qpos, self._qvel, self._ctrl = batch.bind("qpos"), batch.bind("qvel"), batch.bind("ctrl")
        self._tick, self._last = 0, None
        self._clock_ns += int(self.config.gap_between_pushes_s * 1e9)

    def step(self, cmd_twist: np.ndarray) -> tuple[RobotState, np.ndarray]:
        if self._batch is None:
            raise RecordingError("step() before prepare_push()")
        scene = self._scene
        q, qd = scene.joint_positions(self._qpos)[0], scene.joint_velocities(self._qvel)[0]
        if self._last is not None and self._tick % self.config.state_refresh_every:
            q, qd = self._last  # the emulated fault: this tick sees the previous state again
        self._last = (q, qd)
        if not (np.isfinite(q).all() and np.isfinite(qd).all()):
            raise RecordingError("the simulated arm became unstable (non-finite joint state)")
        p, rot, jac = scene.kinematics.pose_and_jacobian(q)
        v_push = np.asarray(cmd_twist[:3], dtype=np.float64) @ PUSH_AXIS
        qd_cmd, sent = self._controller.joint_velocity_command(
            jac, p, rot, scene.ee_start_m, scene.ee_start_rot, np.asarray(v_push), PUSH_AXIS, self._gains)
        self._ctrl[0] = qd_cmd
        state = RobotState(self._clock_ns, q, qd)
        self._batch.rollout(self._substeps)
        self._clock_ns += self._period_ns
        self._tick += 1
        return state, sent

    def end_motion(self) -> None:
        self._batch = None

    def close(self) -> None:
        self._batch = None


# -- real Franka Panda through panda-py ---------------------------------------------------------------
class PandaPyRobot:
    """A Franka Panda through ``panda-py``; untested here (no robot), so deliberately minimal.

    ``start_joint_position_rad``: where each push starts (the published "push-set" pose); None
    leaves the arm where the operator put it. The Jacobian is this package's Panda model, the same
    one the session uses to log J·q̇, so command and log agree. Timestamps: the host's monotonic
    clock when the state is read.
    """

    source = Source.REAL

    def __init__(self, hostname: str, *, start_joint_position_rad: Sequence[float] | None = None,
                 move_speed_factor: float = 0.2, lab: str = ""):
        try:
            panda_py = importlib.import_module("panda_py")
            self._controllers = importlib.import_module("panda_py.controllers")
        except ImportError:
            raise InputError("the Franka backend needs panda-py", hint="pip install panda-python") from None
        from phypush_data.robot.kinematics import panda_kinematics  # numpy only, no MuJoCo

        self._kinematics = panda_kinematics()
        self._panda = panda_py.Panda(hostname)
        self._hostname, self._lab = hostname, lab
        self._q_start = None if start_joint_position_rad is None else np.asarray(start_joint_position_rad, float)
        self._speed_factor = move_speed_factor
        self._ctrl = None
        self._ctx = None
        self._stack = contextlib.ExitStack()

    @property
    def kinematics(self):
        return self._kinematics

    def session_info(self) -> SessionInfo:
        return SessionInfo(robot_model="franka_panda", controller="panda-py IntegratedVelocity joint impedance, "
                           "q̇_d = J⁺·v_des", sample_rate_hz=100.0, source=Source.REAL, lab=self._lab,
                           settings={"backend": "panda-py", "hostname": self._hostname})

    def prepare_push(self, target: PushTarget, motion: PushMotion) -> None:
        if self._q_start is not None:
            self._panda.move_to_joint_position(self._q_start, speed_factor=self._speed_factor)
        self._ctrl = self._controllers.IntegratedVelocity()
        self._panda.start_controller(self._ctrl)
        # the context paces the loop: ok() returns at the next tick of the given frequency
        self._ctx = self._stack.enter_context(self._panda.create_context(frequency=motion.rate_hz))

    def step(self, cmd_twist: np.ndarray) -> tuple[RobotState, np.ndarray]:
        if self._ctx is None:
            raise RecordingError("step() before prepare_push()")
        if not self._ctx.ok():  # panda-py ends the loop on a robot error or reflex
            raise RobotFault("panda-py stopped the control loop (robot error or reflex)")
        state = self._panda.get_state()
        t_ns = time.monotonic_ns()
        q, qd = np.asarray(state.q, dtype=np.float64), np.asarray(state.dq, dtype=np.float64)
        _, _, jac = self._kinematics.pose_and_jacobian(q)
        twist = np.asarray(cmd_twist, dtype=np.float64)
        self._ctrl.set_control(np.linalg.pinv(jac) @ twist)
        return RobotState(t_ns, q, qd), twist

    def end_motion(self) -> None:
        self._stack.close()
        self._ctx = None
        if self._ctrl is not None:
            self._panda.stop_controller()
            self._ctrl = None

    def recover(self) -> None:
        """panda-py's error recovery after a reflex (untested here, like the rest of this class)."""
        try:
            self._panda.recover()
        except Exception as exc:
            raise RecordingError(f"the arm at {self._hostname} did not recover from the error: {exc}") from None

    def close(self) -> None:
        self.end_motion()
