"""Diagnose a damaged recording and write a repaired, fully indexed copy of its complete pushes."""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from phypush_data.errors import RecordingError
from phypush_data.recording.limits import DEFAULT_LIMITS, ReadLimits
from phypush_data.recording.reader import Recording, read_recording
from phypush_data.recording.writer import Recorder
from phypush_data.records import EventKind


@dataclass(frozen=True)
class Repair:
    source: Path
    out: Path
    pushes_kept: int
    pushes_lost: tuple[int, ...]


def diagnose(path: str | Path, *, limits: ReadLimits = DEFAULT_LIMITS) -> list[str]:
    """One line per problem; an empty list means the file is healthy."""
    return list(read_recording(path, limits=limits).integrity.problems)


def recover(path: str | Path, out: str | Path, *, overwrite: bool = False,
            limits: ReadLimits = DEFAULT_LIMITS) -> Repair:
    """Rewrite every complete push of ``path`` into a new, properly closed file ``out``.

    The copy is written to a temporary name beside ``out`` and renamed into place, so ``out`` is
    either absent or complete.
    """
    path, out = Path(path), Path(out)
    if out.resolve() == path.resolve():
        raise RecordingError("--recover must name a new file, not the damaged one", path=out)
    if out.exists() and not overwrite:
        raise RecordingError("output exists; refusing to overwrite", path=out)
    rec: Recording = read_recording(path, limits=limits)
    tmp = out.with_name(f".{out.name}.tmp-{os.getpid()}")
    try:
        with Recorder(tmp, rec.session, overwrite=True) as writer:
            for push in rec.pushes:
                start = push.event(EventKind.PUSH_START)
                t0 = start.t_ns if start is not None else int(push.ee.t_ns[0])
                with writer.push(push.header, t_start_ns=t0) as p:
                    for event in push.events:
                        if event.kind is not EventKind.PUSH_START:
                            p.add_event(event)
                    p.add_ee(push.ee)
                    if push.truth is not None:
                        p.add_truth(push.truth)
                    for flag in push.quality_flags:
                        p.add_quality_flag(flag)
                    if push.failure_reason or (push.status is not None and push.status.value == "failed"):
                        p.fail(push.failure_reason)
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    return Repair(path, out, len(rec.pushes), rec.integrity.incomplete_push_ids)
