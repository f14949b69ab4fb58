"""Read PhyPush recordings back as typed pushes, salvaging files cut off by a crash.

One sequential pass over the file's records (``mcap``'s StreamReader, CRCs checked) serves both
finished and truncated files: a finished file ends with its summary; a truncated one stops at the
last complete chunk, and the reader says how many bytes and which pushes were lost.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.data_stream import ReadDataStream
from mcap.records import Channel, Chunk, Footer, Message, Schema
from mcap.stream_reader import CRCValidationError, StreamReader, breakup_chunk
from zstandard import ZstdError

from phypush_data.errors import ForeignSchemaError, NotMcapError, RecordingError
from phypush_data.recording import channels, codec
from phypush_data.records import (
    EndEffectorSamples,
    EventKind,
    ObjectTruthSamples,
    PushRecord,
    SessionInfo,
)

MCAP_MAGIC = b"\x89MCAP0\r\n"


@dataclass(frozen=True)
class Integrity:
    """What a reader found about a file's health."""

    summary_present: bool  # file was closed properly (footer + summary section)
    crc_ok: bool  # no chunk failed its CRC
    truncated: bool  # data stops before the footer
    bytes_total: int
    bytes_lost: int  # bytes after the last record that could be read
    incomplete_push_ids: tuple[int, ...]  # pushes started but without PUSH_END
    problems: tuple[str, ...] = ()  # one line per problem

    @property
    def ok(self) -> bool:
        return not self.problems


@dataclass(frozen=True)
class Recording:
    path: Path
    session: SessionInfo
    pushes: tuple[PushRecord, ...]  # complete pushes, in file order
    integrity: Integrity
    message_counts: dict[str, int] = field(default_factory=dict)  # topic -> messages read


def check_mcap_file(path: Path) -> int:
    """Raise a clear error unless ``path`` looks like an MCAP file; return its size."""
    if not path.exists():
        raise RecordingError("no such file", path=path)
    if path.is_dir():
        raise RecordingError("is a folder, expected an .mcap file", path=path)
    size = path.stat().st_size
    if size == 0:
        raise NotMcapError("empty file (0 bytes), not an MCAP recording", path=path)
    with open(path, "rb") as f:
        head = f.read(len(MCAP_MAGIC))
    if head != MCAP_MAGIC:
        raise NotMcapError("not an MCAP file (bad magic bytes)", path=path)
    return size


class _PushBuilder:
    """Accumulates one push's messages until its PUSH_END arrives."""

    def __init__(self, header):
        self.header = header
        self.ee: list = []
        self.truth: list = []
        self.events: list = []
        self.end = None

    def build(self, path: Path) -> PushRecord:
        ee = _concat_ee(self.ee, path, self.header.push_id)
        truth = _concat_truth(self.truth, path, self.header.push_id) if self.truth else None
        end = self.end
        return PushRecord(
            header=self.header, ee=ee, truth=truth, events=tuple(self.events), complete=end is not None,
            status=codec.status_from_pb(end) if end is not None else None,
            failure_reason=end.failure_reason if end is not None else "",
            quality_flags=tuple(end.quality_flags) if end is not None else ())


def _concat(blocks: list[dict], names) -> dict[str, np.ndarray]:
    if len(blocks) == 1:  # the common case: one block per push, no copy
        return {name: blocks[0][name] for name in names}
    return {name: np.concatenate([b[name] for b in blocks]) for name in names}


def _concat_ee(blocks: list, path: Path, push_id: int) -> EndEffectorSamples:
    if not blocks:
        raise RecordingError(f"push {push_id} has no end-effector samples", path=path)
    try:
        arrays = [codec.block_arrays(b, codec.EE_FIELDS) | codec.joint_arrays(b) for b in blocks]
    except ValueError as exc:
        raise RecordingError(f"push {push_id}: malformed end-effector block ({exc})", path=path) from None
    cols = _concat(arrays, ["t_ns", *codec.EE_FIELDS])
    for name in ("joint_position_rad", "joint_velocity_radps"):
        parts = [a[name] for a in arrays]
        cols[name] = np.concatenate(parts) if all(p is not None for p in parts) else None
    return EndEffectorSamples(**cols)


def _concat_truth(blocks: list, path: Path, push_id: int) -> ObjectTruthSamples:
    try:
        arrays = [codec.block_arrays(b, codec.TRUTH_FIELDS) for b in blocks]
    except ValueError as exc:
        raise RecordingError(f"push {push_id}: malformed object-truth block ({exc})", path=path) from None
    return ObjectTruthSamples(**_concat(arrays, ["t_ns", *codec.TRUTH_FIELDS]))


class _Scan:
    """State of one pass over a file."""

    def __init__(self, path: Path, size: int):
        self.path, self.size = path, size
        self.schemas: dict[int, Schema] = {}
        self.topics: dict[int, str] = {}
        self.counts: dict[str, int] = {}
        self.t_first_ns, self.t_last_ns = 2**63, -1
        self.session: SessionInfo | None = None
        self.open: dict[int, _PushBuilder] = {}
        self.footer = False
        self.crc_ok = True
        self.good_bytes = 0
        self.problems: list[str] = []

    def check_channel(self, channel: Channel) -> None:
        schema = self.schemas.get(channel.schema_id)
        expected = channels.SCHEMAS.get(channel.topic)
        if expected is None:
            return  # extra topics from other tools are tolerated and ignored
        name = schema.name if schema else "<none>"
        if name != expected.DESCRIPTOR.full_name:
            raise ForeignSchemaError(f"channel {channel.topic} has schema {name!r}, expected "
                                     f"{expected.DESCRIPTOR.full_name!r}", path=self.path)
        self.topics[channel.id] = channel.topic

    def message(self, msg: Message) -> PushRecord | None:
        topic = self.topics.get(msg.channel_id)
        if topic is None:
            return None
        self.counts[topic] = self.counts.get(topic, 0) + 1
        self.t_first_ns = min(self.t_first_ns, msg.log_time)
        self.t_last_ns = max(self.t_last_ns, msg.log_time)
        if topic == channels.TF:
            return None
        pb = channels.SCHEMAS[topic].FromString(msg.data)
        if topic == channels.SESSION:
            self.session = codec.session_from_pb(pb)
            return None
        if self.session is None:
            raise ForeignSchemaError(f"{topic} message before the session info", path=self.path)
        if topic == channels.PUSH:
            self.open[pb.push_id] = _PushBuilder(codec.header_from_pb(pb))
            return None
        builder = self.open.get(pb.push_id)
        if builder is None:
            self.problems.append(f"{topic} message for unknown push {pb.push_id} ignored")
            return None
        if topic == channels.EE_STATE:
            builder.ee.append(pb)
        elif topic == channels.SIM_OBJECT:
            builder.truth.append(pb)
        elif pb.kind == codec._KIND[EventKind.PUSH_END]:
            builder.end = pb
            del self.open[pb.push_id]
            return builder.build(self.path)
        else:
            builder.events.append(codec.event_from_pb(pb, msg.log_time))
        return None


def _indexed_messages(f, scan: _Scan, check_crcs: bool) -> Iterator[Message] | None:
    """Fast path for a properly closed file: the summary lists schemas and channels and only chunk
    CRCs need checking. Returns None when the file has no readable summary."""
    f.seek(-len(MCAP_MAGIC), 2)
    if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
        return None
    f.seek(0)
    try:
        reader = make_reader(f, validate_crcs=check_crcs)
        summary = reader.get_summary()
    except (McapError, EOFError, struct.error, ValueError):
        return None
    if summary is None:
        return None
    scan.schemas.update(summary.schemas)
    for channel in summary.channels.values():
        scan.check_channel(channel)
    return _chunk_messages(f, sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset), check_crcs)


def _chunk_messages(f, chunk_indexes, check_crcs: bool) -> Iterator[Message]:
    """Messages chunk by chunk in file order (the order pushes were written), one chunk in memory.
    mcap's iter_messages either queues the whole file (file order) or re-sorts by log time."""
    for index in chunk_indexes:
        f.seek(index.chunk_start_offset + 1 + 8)  # skip the record's opcode and length
        chunk = Chunk.read(ReadDataStream(f))
        for record in breakup_chunk(chunk, validate_crc=check_crcs):
            if isinstance(record, Message):
                yield record


def _streamed_messages(f, scan: _Scan) -> Iterator[Message]:
    """Salvage path: read records in order and stop cleanly at the first unreadable byte."""
    f.seek(0)
    records = StreamReader(f, validate_crcs=True, record_size_limit=scan.size).records
    while True:
        try:
            record = next(records)
        except StopIteration:
            return
        except CRCValidationError:
            scan.crc_ok = False
            scan.problems.append(f"chunk CRC mismatch after byte {scan.good_bytes}: the rest is dropped")
            return
        except (McapError, EOFError, struct.error, ValueError, ZstdError, RuntimeError):
            return  # a short read or a malformed record: everything from here on is unreadable
        if isinstance(record, Schema):
            scan.schemas[record.id] = record
        elif isinstance(record, Channel):
            scan.check_channel(record)
        elif isinstance(record, Message):
            yield record
            continue
        elif isinstance(record, Footer):
            scan.footer = True
        scan.good_bytes = scan.size if scan.footer else f.tell()


def _scan(path: Path, check_crcs: bool = True) -> Iterator[tuple[_Scan, PushRecord | None]]:
    """Yield (scan state, completed push) lazily, then (scan state, None) once at the end."""
    size = check_mcap_file(path)
    scan = _Scan(path, size)
    yielded: set[int] = set()
    with open(path, "rb") as f:
        messages = _indexed_messages(f, scan, check_crcs)
        if messages is not None:
            try:
                for m in messages:
                    push = scan.message(m)
                    if push is not None:
                        yielded.add(push.header.push_id)
                        yield scan, push
                scan.footer, scan.good_bytes = True, size
            except CRCValidationError:
                scan = _Scan(path, size)  # a bad chunk in a closed file: salvage what precedes it
                messages = None
        if messages is None:
            for m in _streamed_messages(f, scan):
                push = scan.message(m)
                if push is not None and push.header.push_id not in yielded:
                    yield scan, push
    if scan.session is None:
        raise ForeignSchemaError(f"not a PhyPush recording: no {channels.SESSION} channel", path=path)
    yield scan, None


def _integrity(scan: _Scan) -> Integrity:
    truncated = not scan.footer
    problems = list(scan.problems)
    if truncated:
        problems.insert(0, f"truncated: no summary/footer; {scan.size - scan.good_bytes} of {scan.size} bytes "
                           "after the last readable record were lost")
    if scan.open:
        ids = ", ".join(str(i) for i in sorted(scan.open))
        problems.append(f"incomplete push(es) {ids}: started but never ended, not recoverable")
    return Integrity(summary_present=scan.footer, crc_ok=scan.crc_ok, truncated=truncated, bytes_total=scan.size,
                     bytes_lost=0 if scan.footer else scan.size - scan.good_bytes,
                     incomplete_push_ids=tuple(sorted(scan.open)), problems=tuple(problems))


def iter_pushes(path: str | Path, *, check_crcs: bool = True) -> Iterator[PushRecord]:
    """Yield complete pushes one at a time (bounded memory). Damage is not reported here: use
    ``read_recording`` or ``inspect`` for that. A truncated file is always CRC-checked."""
    for _, push in _scan(Path(path), check_crcs):
        if push is not None:
            yield push


def read_recording(path: str | Path, *, check_crcs: bool = True) -> Recording:
    """Read every complete push of a file, with an integrity report. ``check_crcs=False`` skips
    chunk CRCs of a properly closed file (faster; damage then shows only as decode errors)."""
    pushes: list[PushRecord] = []
    scan = None
    for scan, push in _scan(Path(path), check_crcs):
        if push is not None:
            pushes.append(push)
    return Recording(path=Path(path), session=scan.session, pushes=tuple(pushes), integrity=_integrity(scan),
                     message_counts=dict(scan.counts))
