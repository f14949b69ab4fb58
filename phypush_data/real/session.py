"""Logging API for a robot control loop: ``LoggingSession``.

A robot program calls ``start_push`` → ``log`` once per control tick → ``end_push``. ``log`` only
copies the sample into a bounded in-memory queue (no I/O, no numpy maths, no lock), so it costs
microseconds. A writer thread, asleep until the push ends (or the queue is half full in a long
push), computes the end-effector (EE) pose and twist from the joint data with the kinematic model
where the robot gives no EE twist itself, writes through the crash-safe ``Recorder`` in blocks,
runs the data-quality guards and records their flags on the push. When the queue is full a
sample is dropped and counted (flag ``dropped_samples``), never waited for.

``end_push`` waits until the push is on disk (the loop is idle then) and returns a
``PushSummary``. Each kind of quality problem is warned about once per session
(``DataQualityWarning``); later repeats go to the logger.
"""
from __future__ import annotations

import logging
import math
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from phypush_data.errors import InputError, PhyPushError, RecordingError
from phypush_data.real.guards import GuardConfig
from phypush_data.real.session_writer import DROPPED_SAMPLES, Control, Inbox, PushSummary, SessionWriter
from phypush_data.recording import Recorder
from phypush_data.records import (InclineMeasurement, Labels, MassSource, MuSource, ObjectGeometry, PushHeader,
                                  SessionInfo)

logger = logging.getLogger(__name__)

CUBE_15CM = ObjectGeometry("box", (0.15, 0.15, 0.15))


class DataQualityWarning(UserWarning):
    """A logged push has a data-quality problem (it is flagged on the push, not repaired)."""


@dataclass(frozen=True)
class SessionConfig:
    queue_samples: int = 8192  # 82 s at 100 Hz; the writer is woken when half of it is used
    # EE samples per block written. A push is readable only once PUSH_END is written, so writing
    # during the push adds no crash safety, while each block costs ~2 ms of GIL-holding numpy and
    # protobuf work that would compete with the control loop: an ordinary push is written at its end.
    block_samples: int = 1000
    end_timeout_s: float = 60.0  # end_push gives up waiting for the writer after this
    fsync: bool = False  # also force each completed push to the disk (power-loss safety)
    tf_stride: int = 4  # /tf transform every k-th sample, for viewers (0 = none)
    guards: GuardConfig | None = None  # None: defaults at the session's sample rate

    def __post_init__(self) -> None:
        if self.queue_samples < 2 or self.block_samples < 1 or self.end_timeout_s <= 0:
            raise InputError("need queue_samples ≥ 2, block_samples ≥ 1 and end_timeout_s > 0")


@dataclass(frozen=True)
class LogStats:
    n_logged: int
    n_dropped: int
    worst_log_latency_s: float  # slowest single log() call of the session
    mean_log_latency_s: float


def make_labels(mass_kg: float | None, *, mu: float | None = None, incline: InclineMeasurement | None = None,
                mass_source: MassSource = MassSource.SCALE, mu_source: MuSource | None = None) -> Labels:
    """Labels from what the operator knows: a weighed mass, and μ as a value or an incline
    measurement (μ then computed by ``phypush_data.real.incline``)."""
    if mass_kg is not None and not (math.isfinite(mass_kg) and mass_kg > 0):
        raise InputError(f"mass must be a positive number of kg, got {mass_kg}")
    if mu is not None and incline is not None:
        raise InputError("give μ either as a value or as an incline measurement, not both")
    if incline is not None:
        from phypush_data.real.incline import mu_from_incline  # written alongside; imported when used

        mu, mu_source = mu_from_incline(incline).mu_mean, MuSource.INCLINE
    if mu is not None and not (math.isfinite(mu) and mu >= 0):
        raise InputError(f"μ must be a number ≥ 0, got {mu}")
    if mu is None:
        mu_source = MuSource.UNKNOWN
    elif mu_source is None or mu_source is MuSource.UNKNOWN:
        mu_source = MuSource.OTHER
    return Labels(mass_kg=mass_kg, mass_source=mass_source if mass_kg is not None else MassSource.UNKNOWN,
                  mu=mu, mu_source=mu_source, incline=incline)



class LoggingSession:
    """One recording file written from a robot control loop (see the module doc).

    ``kinematics`` (e.g. ``phypush_data.robot.kinematics.panda_kinematics()``) turns logged joint
    positions/velocities into the EE pose and twist; without it, log the EE twist yourself.
    """

    def __init__(self, path: str | Path, session: SessionInfo, *, kinematics=None,
                 config: SessionConfig = SessionConfig(), overwrite: bool = False):
        self.path = Path(path)
        self.session = session
        self.config = config
        self.kinematics = kinematics
        guards = config.guards or GuardConfig.for_rate(session.sample_rate_hz)
        self._queue = Inbox(config.queue_samples)
        recorder = Recorder(self.path, session, overwrite=overwrite, tf_stride=config.tf_stride, fsync=config.fsync)
        self._writer = SessionWriter(recorder, kinematics, config.block_samples, guards, self._queue)
        self._writer.start()
        self._push_id: int | None = None
        self._next_push_id = self._in_push = self._dropped_in_push = 0
        self._n_logged = self._n_dropped = self._latency_sum_ns = self._latency_worst_ns = 0
        self._warned: set[str] = set()
        self._closed = False

    def __enter__(self) -> "LoggingSession":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if self._push_id is not None:
            self.abort_push("session left with the push open" if exc is None else f"{exc_type.__name__}: {exc}")
        self.close()

    def start_push(self, object_id: str, surface_id: str, *, mass_kg: float | None, mu: float | None = None,
                   incline: InclineMeasurement | None = None, mass_source: MassSource = MassSource.SCALE,
                   mu_source: MuSource | None = None, geometry: ObjectGeometry = CUBE_15CM,
                   commanded_speed_mps: float = 0.08, direction: tuple[float, float, float] = (0.0, 1.0, 0.0),
                   seed: int | None = None, notes: str = "") -> int:
        """Open the next push (ids count up from 0); returns its id."""
        self._check_open()
        if self._push_id is not None:
            raise RecordingError(f"push {self._push_id} is still open: call end_push() first", path=self.path)
        d = np.asarray(direction, dtype=np.float64)
        if d.shape != (3,) or not abs(float(np.linalg.norm(d)) - 1.0) < 1e-6:
            raise InputError(f"push direction must be a unit 3-vector, got {direction}")
        labels = make_labels(mass_kg, mu=mu, incline=incline, mass_source=mass_source, mu_source=mu_source)
        header = PushHeader(push_id=self._next_push_id, object_id=object_id, geometry=geometry,
                            surface_id=surface_id, commanded_speed_mps=float(commanded_speed_mps),
                            direction=tuple(float(x) for x in d), labels=labels, seed=seed, notes=notes)
        self._queue.send(Control("begin", header=header), wake=False)  # the loop may start at once
        self._push_id, self._next_push_id = header.push_id, header.push_id + 1
        self._in_push = self._dropped_in_push = 0
        return header.push_id

    def log(self, t_ns: int, *, cmd_linear_velocity_mps, joint_position_rad=None, joint_velocity_radps=None,
            ee_position_m=None, ee_orientation_xyzw=None, ee_linear_velocity_mps=None,
            ee_angular_velocity_radps=None, cmd_angular_velocity_radps=None) -> None:
        """Log one control tick. ``t_ns``: the robot's timestamp of the state (int ns); vectors in
        the robot base frame. Give joint data (with a kinematic model) and/or the EE twist, and the
        commanded twist (angular: zero when omitted). Never blocks: a full queue drops the sample
        and flags the push."""
        start = time.perf_counter_ns()
        if self._push_id is None:
            raise RecordingError("log() outside a push: call start_push() first", path=self.path)
        if self._writer.error is not None and self._writer.error_push_id == self._push_id:
            raise RecordingError(f"the writer thread failed: {self._writer.error}", path=self.path) from self._writer.error
        if cmd_linear_velocity_mps is None:
            raise InputError("log() needs the commanded linear velocity (cmd_linear_velocity_mps)")
        if self._in_push == 0 and ee_linear_velocity_mps is None and (
                self.kinematics is None or joint_position_rad is None or joint_velocity_radps is None):
            raise InputError("log() needs ee_linear_velocity_mps, or joint positions and velocities with a "
                             "kinematic model (LoggingSession(..., kinematics=panda_kinematics()))")
        # field order: session_writer's sample layout (_FIELDS)
        row = (int(t_ns), _copy(joint_position_rad), _copy(joint_velocity_radps), _copy(ee_position_m),
               _copy(ee_orientation_xyzw), _copy(ee_linear_velocity_mps), _copy(ee_angular_velocity_radps),
               _copy(cmd_linear_velocity_mps), _copy(cmd_angular_velocity_radps))
        if self._queue.offer(row):
            self._in_push += 1
            self._n_logged += 1
        else:
            self._dropped_in_push += 1
            self._n_dropped += 1
        took = time.perf_counter_ns() - start
        self._latency_sum_ns += took
        if took > self._latency_worst_ns:
            self._latency_worst_ns = took

    def end_push(self, *, failure_reason: str = "") -> PushSummary:
        """Close the push (status FAILED when ``failure_reason`` is given, e.g. "e-stop"); waits
        until it is on disk and returns its summary with the quality issues found."""
        self._check_open()
        if self._push_id is None:
            raise RecordingError("end_push() without start_push()", path=self.path)
        msg = Control("finish", failure_reason=failure_reason, n_dropped=self._dropped_in_push)
        self._queue.send(msg)
        finished = msg.done.wait(self.config.end_timeout_s)
        self._push_id = None
        if not finished:
            raise RecordingError(f"the writer did not finish the push within {self.config.end_timeout_s} s",
                                 path=self.path)
        if isinstance(msg.error, PhyPushError):
            raise msg.error
        if msg.error is not None:
            raise RecordingError(f"the writer thread failed: {msg.error}", path=self.path) from msg.error
        summary = msg.summary
        self._report(summary)
        return summary

    def abort_push(self, reason: str = "aborted") -> None:
        """Drop the open push: it stays in the file as incomplete (no PUSH_END), never as good data."""
        if self._push_id is None:
            return
        self._queue.send(Control("abort", failure_reason=reason))
        self._push_id = None

    @property
    def stats(self) -> LogStats:
        n = self._n_logged + self._n_dropped
        return LogStats(n_logged=self._n_logged, n_dropped=self._n_dropped,
                        worst_log_latency_s=self._latency_worst_ns * 1e-9,
                        mean_log_latency_s=self._latency_sum_ns * 1e-9 / n if n else 0.0)

    def close(self) -> None:
        """Finish the file (summary section). Safe to call twice."""
        if self._closed:
            return
        self._closed = True
        self._queue.send(Control("stop"))
        self._writer.join()
        self._writer.recorder.close()

    # -- internals ----------------------------------------------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            raise RecordingError("the logging session is closed", path=self.path)

    def _report(self, summary: PushSummary) -> None:
        problems = [(i.flag, i.message) for i in summary.issues]
        if summary.n_dropped:
            problems.append((DROPPED_SAMPLES, f"{summary.n_dropped} samples dropped: the writer fell behind "
                                              f"(queue of {self.config.queue_samples} full)"))
        for flag, message in problems:
            text = f"{self.path.name} push {summary.push_id}: {message}"
            if flag in self._warned:
                logger.info(text)
            else:
                self._warned.add(flag)
                warnings.warn(f"{text} [flag '{flag}'; further pushes with this flag are logged, not warned]",
                              DataQualityWarning, stacklevel=3)


def _copy(values) -> np.ndarray | None:
    """A private float64 copy: robot drivers often reuse their state buffers between ticks."""
    return None if values is None else np.array(values, dtype=np.float64)
