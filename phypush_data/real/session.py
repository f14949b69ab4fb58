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
import threading
import time
import warnings
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from phypush_data.errors import EmptyPushError, InputError, PhyPushError, RecordingError
from phypush_data.real.guards import GuardConfig, QualityIssue, check_push
from phypush_data.recording import Recorder
from phypush_data.records import (EndEffectorSamples, InclineMeasurement, Labels, MassSource, MuSource, ObjectGeometry,
                                  PushHeader, PushStatus, SessionInfo)

logger = logging.getLogger(__name__)

CUBE_15CM = ObjectGeometry("box", (0.15, 0.15, 0.15))
DROPPED_SAMPLES = "dropped_samples"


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
class PushSummary:
    push_id: int
    n_samples: int  # written
    n_dropped: int  # lost because the queue was full
    duration_s: float  # first to last sample timestamp
    status: PushStatus
    failure_reason: str
    issues: tuple[QualityIssue, ...]
    flags: tuple[str, ...]  # as written on the push (issues' flags + dropped_samples)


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


# -- messages from the control loop to the writer thread -------------------------------------------
# A sample is a plain tuple (cheapest to build):
# (t_ns, q, dq, ee_position, ee_orientation_xyzw, ee_linear_velocity, ee_angular_velocity, cmd_lin, cmd_ang)
_T = 0
_FIELDS = ((None, "joint positions"), (None, "joint velocities"), (3, "EE position"), (4, "EE orientation"),
           (3, "EE linear velocity"), (3, "EE angular velocity"), (3, "commanded linear velocity"),
           (3, "commanded angular velocity"))  # (numbers per sample, name) of row[1:]


@dataclass
class _Control:
    """begin (header) / finish (failure_reason, n_dropped; answered through done) / abort / stop."""

    kind: str
    header: PushHeader | None = None
    failure_reason: str = ""
    n_dropped: int = 0
    done: threading.Event = field(default_factory=threading.Event)
    summary: PushSummary | None = None
    error: BaseException | None = None


class _Aborted(Exception):
    """Thrown into an open push to leave it incomplete (no PUSH_END)."""


class _Inbox:
    """Bounded single-producer, single-consumer queue that costs the producer no lock and no wake-up.

    ``queue.Queue`` takes a mutex and signals a condition on every put, so the control loop waits
    whenever the writer thread holds that mutex and is descheduled; and every wake-up of the writer
    needs the GIL, which a busy loop then gives up only after the 5 ms switch interval (both
    measured as ms-long log() stalls). ``deque.append``/``popleft`` are atomic in CPython, so the
    loop only appends. The writer sleeps until a control message (end_push, close) or until the
    queue is half full: during an ordinary push it never runs at all."""

    def __init__(self, capacity: int):
        self._items, self._capacity, self._wake = deque(), capacity, threading.Event()
        self._nudge_at = capacity // 2

    def offer(self, item) -> bool:
        n = len(self._items)
        if n >= self._capacity:
            return False
        self._items.append(item)
        if n + 1 == self._nudge_at:
            self._wake.set()  # a long push: let the writer catch up before samples drop
        return True

    def send(self, item, *, wake: bool = True) -> None:
        """A control message: never dropped; wakes the writer unless it can wait."""
        self._items.append(item)
        if wake:
            self._wake.set()

    def take(self):
        while True:
            try:
                return self._items.popleft()
            except IndexError:
                self._wake.wait()
                self._wake.clear()  # items appended meanwhile are found by the next popleft


def _stack(rows: list[tuple], index: int, width: int | None, name: str) -> np.ndarray | None:
    if rows[0][index] is None:
        return None
    a = np.stack([r[index] for r in rows]).astype(np.float64, copy=False)
    if a.ndim != 2 or (width is not None and a.shape[1] != width):
        raise InputError(f"{name} must hold {width or 'J'} numbers per sample, got shape {a.shape[1:]}")
    return a


class _Writer(threading.Thread):
    """Owns the Recorder once the session has started; all file writes happen here."""

    def __init__(self, recorder: Recorder, kinematics, config: SessionConfig, guards: GuardConfig,
                 inbox: _Inbox):
        super().__init__(name="phypush-session-writer", daemon=True)
        self.recorder, self.kinematics, self.config, self.guards, self.inbox = recorder, kinematics, config, guards, inbox
        self.error: BaseException | None = None  # the first failure of the current push ...
        self.error_push_id: int | None = None  # ... and that push's id
        self._last_t_ns: int | None = None  # of the previous push: pushes must not overlap in time
        self._reset(None)

    def run(self) -> None:
        while True:
            item = self.inbox.take()
            kind = "sample" if type(item) is tuple else item.kind
            if kind == "stop":
                self._abandon("session closed with the push still open")
                return
            try:
                if kind == "sample":
                    if self.error is None and self._header is not None:
                        self._sample(item)
                elif kind == "begin":
                    self._reset(item.header)
                elif kind == "finish":
                    self._finish(item)
                else:
                    self._abandon(item.failure_reason)
            except BaseException as exc:  # surfaced to the control loop on its next call
                if self.error is None:
                    self.error = exc
                    self.error_push_id = self._header.push_id if self._header is not None else None
                self._abandon(f"writer error: {exc}")
                if kind == "finish":
                    item.error = self.error
                    item.done.set()

    # -- per push ---------------------------------------------------------------------------------
    def _reset(self, header: PushHeader | None) -> None:
        self.error, self.error_push_id = None, None
        self._header, self._cm, self._push = header, None, None  # the push opens at its first sample
        self._pending: list[tuple] = []
        self._blocks: list[dict[str, np.ndarray | None]] = []
        self._signature: tuple[bool, ...] | None = None

    def _sample(self, row: tuple) -> None:
        signature = tuple(x is None for x in row[1:])
        if self._signature is None:
            self._signature = signature
            t0 = row[_T]
            if self._last_t_ns is not None and t0 <= self._last_t_ns:
                raise RecordingError(f"push {self._header.push_id} starts at t = {t0} ns, not after the previous "
                                     f"push's last sample ({self._last_t_ns} ns); pushes must not overlap in time",
                                     path=self.recorder.path)
            self._cm = self.recorder.push(self._header, t_start_ns=t0)
            self._push = self._cm.__enter__()
        elif signature != self._signature:
            n = sum(len(b["t_ns"]) for b in self._blocks) + len(self._pending)
            raise InputError(f"push {self._header.push_id}: sample {n} gives a different set of fields than "
                             "the push's first sample; log the same fields every tick")
        self._pending.append(row)
        if len(self._pending) >= self.config.block_samples:
            self._write_block()

    def _write_block(self) -> None:
        rows, self._pending = self._pending, []
        n = len(rows)
        t = np.fromiter((r[_T] for r in rows), dtype=np.int64, count=n)
        q, dq, pos, quat, vel, omega, cmd_v, cmd_w = (_stack(rows, i + 1, width, name)
                                                      for i, (width, name) in enumerate(_FIELDS))
        if q is not None and dq is not None and q.shape != dq.shape:
            raise InputError(f"joint positions {q.shape[1:]} and velocities {dq.shape[1:]} differ in size")
        if self.kinematics is not None and q is not None and dq is not None and (vel is None or pos is None):
            # the robot's EE twist is J(q)·q̇, exactly as the published logger computed it
            given = (pos, quat, vel, omega)
            pos, quat, vel, omega = (g if g is not None else k for g, k in zip(given, self.kinematics.ee_state(q, dq)))
        nan3 = np.full((n, 3), np.nan)  # not measured: NaN, never a made-up value
        samples = EndEffectorSamples(
            t_ns=t, position_m=pos if pos is not None else nan3,
            orientation_xyzw=quat if quat is not None else np.full((n, 4), np.nan),
            linear_velocity_mps=vel, angular_velocity_radps=omega if omega is not None else nan3,
            cmd_linear_velocity_mps=cmd_v,
            cmd_angular_velocity_radps=cmd_w if cmd_w is not None else np.zeros((n, 3)),
            joint_position_rad=q, joint_velocity_radps=dq)
        self._push.add_ee(samples)
        self._blocks.append({"t_ns": t, "v": vel, "q": q, "dq": dq})

    def _finish(self, msg: _Control) -> None:
        header = self._header
        if self.error is not None:
            msg.error = self.error
            msg.done.set()
            return
        if header is None:
            raise RecordingError("end_push() without an open push")
        if self._pending:
            self._write_block()
        if self._push is None:
            self._header = None
            raise EmptyPushError(f"push {header.push_id} has no samples: call log() between start_push() and "
                                 "end_push()", path=self.recorder.path)
        cols = {k: (np.concatenate([b[k] for b in self._blocks]) if self._blocks[0][k] is not None else None)
                for k in ("t_ns", "v", "q", "dq")}
        issues = check_push(cols["t_ns"], self.guards, ee_linear_velocity_mps=cols["v"],
                            joint_position_rad=cols["q"], joint_velocity_radps=cols["dq"])
        flags = [i.flag for i in issues]
        if msg.n_dropped:
            flags.append(DROPPED_SAMPLES)
        for flag in flags:
            self._push.add_quality_flag(flag)
        if msg.failure_reason:
            self._push.fail(msg.failure_reason)
        self._cm.__exit__(None, None, None)  # PUSH_END + flush: the push is now safe on disk
        t = cols["t_ns"]
        self._last_t_ns = int(t[-1])
        msg.summary = PushSummary(
            push_id=header.push_id, n_samples=len(t), n_dropped=msg.n_dropped, duration_s=(int(t[-1]) - int(t[0])) * 1e-9,
            status=PushStatus.FAILED if msg.failure_reason else PushStatus.OK, failure_reason=msg.failure_reason,
            issues=issues, flags=tuple(dict.fromkeys(flags)))
        self._header, self._cm, self._push = None, None, None
        msg.done.set()

    def _abandon(self, reason: str) -> None:
        """Leave the open push incomplete: the reader then reports it as lost, never as good data."""
        cm, self._cm, self._push, self._header = self._cm, None, None, None
        if cm is not None:
            logger.warning("push left incomplete: %s", reason)
            try:
                cm.__exit__(_Aborted, _Aborted(reason), None)
            except _Aborted:
                pass


class LoggingSession:
    """One recording file written from a robot control loop (see the module doc).

    ``kinematics`` (e.g. ``phypush_data.sim.kinematics.panda_kinematics()``) turns logged joint
    positions/velocities into the EE pose and twist; without it, log the EE twist yourself.
    """

    def __init__(self, path: str | Path, session: SessionInfo, *, kinematics=None,
                 config: SessionConfig = SessionConfig(), overwrite: bool = False):
        self.path = Path(path)
        self.session = session
        self.config = config
        self.kinematics = kinematics
        guards = config.guards or GuardConfig.for_rate(session.sample_rate_hz)
        self._queue = _Inbox(config.queue_samples)
        recorder = Recorder(self.path, session, overwrite=overwrite, tf_stride=config.tf_stride, fsync=config.fsync)
        self._writer = _Writer(recorder, kinematics, config, guards, self._queue)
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
        self._queue.send(_Control("begin", header=header), wake=False)  # the loop may start at once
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
        msg = _Control("finish", failure_reason=failure_reason, n_dropped=self._dropped_in_push)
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
        self._queue.send(_Control("abort", failure_reason=reason))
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
        self._queue.send(_Control("stop"))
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
