"""The writer thread of a ``LoggingSession`` and the lock-free inbox the control loop feeds it.

Everything here runs off the control loop: stacking the queued samples into blocks, computing the
EE state from joint data where the robot gives none, writing through the crash-safe ``Recorder``,
and running the data-quality guards when a push ends. ``session.py`` is the public side.
"""
from __future__ import annotations

import logging
import threading
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from phypush_data.errors import EmptyPushError, InputError, RecordingError
from phypush_data.real.guards import GuardConfig, QualityIssue, check_push
from phypush_data.recording import Recorder
from phypush_data.records import EndEffectorSamples, PushHeader, PushStatus

logger = logging.getLogger(__name__)

DROPPED_SAMPLES = "dropped_samples"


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



# -- messages from the control loop to the writer thread -------------------------------------------
# A sample is a plain tuple (cheapest to build):
# (t_ns, q, dq, ee_position, ee_orientation_xyzw, ee_linear_velocity, ee_angular_velocity, cmd_lin, cmd_ang)
_T = 0
_FIELDS = ((None, "joint positions"), (None, "joint velocities"), (3, "EE position"), (4, "EE orientation"),
           (3, "EE linear velocity"), (3, "EE angular velocity"), (3, "commanded linear velocity"),
           (3, "commanded angular velocity"))  # (numbers per sample, name) of row[1:]


@dataclass
class Control:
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


class Inbox:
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


class SessionWriter(threading.Thread):
    """Owns the Recorder once the session has started; all file writes happen here."""

    def __init__(self, recorder: Recorder, kinematics, block_samples: int, guards: GuardConfig,
                 inbox: Inbox):
        super().__init__(name="phypush-session-writer", daemon=True)
        self.recorder, self.kinematics, self.guards, self.inbox = recorder, kinematics, guards, inbox
        self.block_samples = block_samples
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
        if len(self._pending) >= self.block_samples:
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

    def _finish(self, msg: Control) -> None:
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
