"""Bounded, sequential reading of MCAP records, for files that nobody here wrote.

mcap's StreamReader trusts the lengths a file declares: a 2^50 length field becomes a MemoryError,
and a 32 kB zstd chunk that declares 1 GiB is inflated to 1 GiB and then walked record by record.
Here every declared length is checked against the bytes really there and against ``ReadLimits``
before anything is allocated or read, and a chunk decompresses into at most the size it declares
plus one byte (enough to catch a chunk that lies). mcap's own record classes (``Chunk.read``,
``Message.read``, ...) do the parsing, through a stream that refuses to read past the record.

Damage raises ``DamagedRecord`` (naming the byte offset) and a cut-off file raises mcap's
``EndOfFile``; the reader turns both into problem lines and keeps what came before.
"""
from __future__ import annotations

import io
import struct
import zlib
from typing import BinaryIO, Callable, Iterator

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, DataEnd, Footer, Header, McapRecord, Message, Schema

from phypush_data.errors import RecordingError
from phypush_data.recording.limits import MIB, ReadLimits

MCAP_MAGIC = b"\x89MCAP0\r\n"
RECORD_HEADER_BYTES = 9  # opcode (1 byte) + length (8 bytes)
_LIMIT_HINT = "raise the limit with --max-chunk-mib or ReadLimits if the file is genuine"


class DamagedRecord(RecordingError):
    """Bytes that do not parse as what they claim to be: corruption, or a length that lies."""


class ChunkCrcMismatch(DamagedRecord):
    """A chunk's data does not match its CRC."""


class LimitExceeded(DamagedRecord):
    """A record that would need more memory than ``ReadLimits`` allows."""


def _name(opcode: int) -> str:
    try:
        return Opcode(opcode).name.lower().replace("_", " ")
    except ValueError:
        return f"opcode 0x{opcode:02x}"


def _mib(n_bytes: int) -> str:
    return f"{n_bytes / MIB:.4g} MiB" if n_bytes >= MIB else f"{n_bytes} bytes"


class _RecordBytes(ReadDataStream):
    """One record's bytes, already in memory, read through the interface mcap's record parsers
    use: a length field can neither allocate nor read past the record that holds it."""

    def __init__(self, data: bytes):
        super().__init__(io.BytesIO(b""))  # the inherited methods all go through read() below
        self._data, self._pos = data, 0

    @property
    def count(self) -> int:
        return self._pos

    def read(self, length: int) -> bytes:
        if not 0 <= length <= len(self._data) - self._pos:
            raise DamagedRecord(f"a length field of {length} bytes runs past the record "
                                f"({len(self._data) - self._pos} bytes left in it)")
        start = self._pos
        self._pos = start + length
        return self._data[start:self._pos]

    def _unpack(self, fmt: struct.Struct) -> int:
        if fmt.size > len(self._data) - self._pos:
            raise DamagedRecord(f"the record ends inside a {fmt.size}-byte field")
        (value,) = fmt.unpack_from(self._data, self._pos)
        self._pos += fmt.size
        return value

    def read1(self) -> int:
        return self._unpack(_U8)

    def read2(self) -> int:
        return self._unpack(_U16)

    def read4(self) -> int:
        return self._unpack(_U32)

    def read8(self) -> int:
        return self._unpack(_U64)


_U8, _U16, _U32, _U64 = (struct.Struct(f) for f in ("<B", "<H", "<I", "<Q"))
_HEADER = struct.Struct("<BQ")  # a record's opcode and length
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # a message's channel id, sequence, log and publish time (ns)

_Parser = Callable[[_RecordBytes, int], McapRecord]
_IN_CHUNK: dict[int, _Parser] = {
    Opcode.SCHEMA: lambda s, n: Schema.read(s),
    Opcode.CHANNEL: lambda s, n: Channel.read(s),
    Opcode.MESSAGE: Message.read,
}
# Everything else in the data section (indexes, attachments, ...) is read past unparsed.
_DATA_SECTION: dict[int, _Parser] = {**_IN_CHUNK, Opcode.CHUNK: lambda s, n: Chunk.read(s),
                                     Opcode.DATA_END: lambda s, n: DataEnd.read(s),
                                     Opcode.HEADER: lambda s, n: Header.read(s)}
# The summary repeats what the data section said: it is only CRC-checked, so damage there (a
# flipped schema name, say) cannot refuse a file whose every push has been read.
_SUMMARY_SECTION: dict[int, _Parser] = {}


def _where(opcode: int, offset: int, inside: str = "") -> str:
    """Built only when there is something to report: naming every record costs a tenth of a read."""
    return f"{inside}{_name(opcode)} record at byte {offset}" + (" inside it" if inside else "")


def _parse(body: bytes, parser: _Parser, where: Callable[[], str]) -> McapRecord:
    """Parse one record body; trailing bytes are fields newer than this reader and are ignored."""
    try:
        return parser(_RecordBytes(body), len(body))
    except DamagedRecord as exc:
        raise DamagedRecord(f"{where()}: {exc}") from None
    except (UnicodeDecodeError, struct.error) as exc:
        raise DamagedRecord(f"{where()}: malformed ({type(exc).__name__}: {exc})") from None


def _decompress(chunk: Chunk, where: str) -> bytes:
    """The chunk's records, never more than the size it declares plus one byte."""
    declared = chunk.uncompressed_size
    if chunk.compression == "":
        data = chunk.data
    elif chunk.compression == "zstd":
        try:
            with zstandard.ZstdDecompressor().stream_reader(chunk.data) as reader:
                parts, n = [], 0
                while n <= declared:
                    piece = reader.read(declared + 1 - n)
                    if not piece:
                        break
                    parts.append(piece)
                    n += len(piece)
            data = b"".join(parts)
        except zstandard.ZstdError as exc:
            raise DamagedRecord(f"{where}: corrupt zstd data ({exc})") from None
    elif chunk.compression == "lz4":
        import lz4.frame  # an mcap extra; only files written with lz4 need it

        try:
            data = lz4.frame.LZ4FrameDecompressor().decompress(chunk.data, max_length=declared + 1)
        except RuntimeError as exc:
            raise DamagedRecord(f"{where}: corrupt lz4 data ({exc})") from None
    else:
        raise DamagedRecord(f"{where}: unknown compression {chunk.compression!r}")
    if len(data) != declared:
        got = f"more than {declared}" if len(data) > declared else str(len(data))
        raise DamagedRecord(f"{where}: declares {declared} bytes uncompressed but holds {got}")
    return data


class RecordStream:
    """The top-level records of one MCAP file in file order, every length checked before use.

    Iterating yields ``(offset, record)`` per record: parsed for those a reader needs (schemas,
    channels, messages, chunks, the footer last), None for the rest. It raises ``EndOfFile``
    where the file is cut off and ``DamagedRecord`` at the first damage. Damage after the data
    (summary, footer) that leaves every message readable is collected in ``problems`` instead.
    """

    def __init__(self, f: BinaryIO, size: int, limits: ReadLimits, *, check_crcs: bool):
        self.size, self.limits, self.check_crcs = size, limits, check_crcs
        self.problems: list[str] = []
        self.data_crc_ok = True
        self.inflated_bytes = 0  # decompressed so far, against limits.decompressed_budget_bytes
        self._f = f
        self._pos = 0
        self._crc: int | None = 0 if check_crcs else None  # of the data section, then of the summary
        self._summary_start: int | None = None  # first byte after the DataEnd record
        self._summary_offsets_start: int | None = None  # first SummaryOffset record
        f.seek(0)

    @property
    def position(self) -> int:
        """Bytes consumed: the end of the last record read."""
        return self._pos

    def _read(self, n_bytes: int) -> bytes:
        data = self._f.read(n_bytes)  # n_bytes is checked against the file and the limits first
        if len(data) != n_bytes:
            raise EndOfFile()  # the file shrank while being read
        self._pos += n_bytes
        if self._crc is not None:
            self._crc = zlib.crc32(data, self._crc)
        return data

    def __iter__(self) -> Iterator[tuple[int, McapRecord | None]]:
        if self._read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise DamagedRecord("byte 0: not the MCAP magic")
        while True:
            offset = self._pos
            if self.size - offset < RECORD_HEADER_BYTES:
                raise EndOfFile()
            crc_before = self._crc
            head = self._read(RECORD_HEADER_BYTES)
            opcode, length = _HEADER.unpack(head)
            self._check_length(opcode, length, offset)
            body = self._read(length)
            if opcode == Opcode.FOOTER:
                yield offset, self._footer(head, body, offset, crc_before)
                return
            parsers = _DATA_SECTION if self._summary_start is None else _SUMMARY_SECTION
            parser = parsers.get(opcode)
            if parser is None:
                if opcode == Opcode.SUMMARY_OFFSET and self._summary_offsets_start is None:
                    self._summary_offsets_start = offset
                yield offset, None  # a record read past: the caller still sees the progress
                continue
            if opcode == Opcode.HEADER:  # nothing here needs its names, but other tools parse them
                try:
                    _parse(body, parser, lambda: _where(opcode, offset))
                except DamagedRecord as exc:
                    self.problems.append(f"{exc}; other MCAP tools may refuse the file")
                yield offset, None
                continue
            record = _parse(body, parser, lambda: _where(opcode, offset))
            if isinstance(record, DataEnd):
                self._data_end(record, crc_before, offset)
            yield offset, record

    def chunk_records(self, chunk: Chunk, offset: int) -> Iterator[McapRecord]:
        """The schemas, channels and messages inside one chunk, one at a time (a chunk of a million
        tiny messages must not become a million objects at once); DamagedRecord where it breaks."""
        where = f"chunk at byte {offset}"
        declared = chunk.uncompressed_size
        if declared > self.limits.max_decompressed_bytes:
            raise LimitExceeded(f"{where} declares {declared} bytes uncompressed, over the "
                                f"{_mib(self.limits.max_decompressed_bytes)} limit", hint=_LIMIT_HINT)
        budget = self.limits.decompressed_budget_bytes(self.size)
        if self.inflated_bytes + declared > budget:
            raise LimitExceeded(f"{where}: the chunks would decompress to more than {_mib(budget)} in all "
                                f"({self.limits.max_inflation}x the file size)", hint=_LIMIT_HINT)
        self.inflated_bytes += declared
        data = _decompress(chunk, where)
        if self.check_crcs and chunk.uncompressed_crc != 0:
            crc = zlib.crc32(data)
            if crc != chunk.uncompressed_crc:
                raise ChunkCrcMismatch(f"{where}: CRC mismatch (stored {chunk.uncompressed_crc:#010x}, "
                                       f"computed {crc:#010x})")
        return self._records_in(data, f"{where}, ")

    @staticmethod
    def _records_in(data: bytes, inside: str) -> Iterator[McapRecord]:
        pos, end = 0, len(data)
        while pos < end:
            if end - pos < RECORD_HEADER_BYTES:
                raise DamagedRecord(f"{inside.rstrip(', ')}: {end - pos} stray bytes at its end")
            opcode, length = _HEADER.unpack_from(data, pos)
            parser = _IN_CHUNK.get(opcode)
            if parser is None:  # the spec's chunks hold only these; anything else is corruption,
                # or a chunk of empty records that would take minutes to walk
                raise DamagedRecord(f"{_where(opcode, pos, inside)}: a chunk holds only schema, channel "
                                    "and message records")
            body_start = pos + RECORD_HEADER_BYTES
            if length > end - body_start:
                raise DamagedRecord(f"{_where(opcode, pos, inside)} declares {length} bytes, past the end "
                                    "of the chunk")
            if opcode == Opcode.MESSAGE:  # most records: one unpack instead of five stream reads
                if length < _MESSAGE_HEAD.size:
                    raise DamagedRecord(f"{_where(opcode, pos, inside)}: {length} bytes, too short for a "
                                        "message")
                channel_id, sequence, log_time, publish_time = _MESSAGE_HEAD.unpack_from(data, body_start)
                yield Message(channel_id=channel_id, sequence=sequence, log_time=log_time,
                              publish_time=publish_time, data=data[body_start + _MESSAGE_HEAD.size:body_start + length])
            else:
                at = pos
                yield _parse(data[body_start:body_start + length], parser,
                             lambda: _where(opcode, at, inside))
            pos = body_start + length

    # -- internals -----------------------------------------------------------------------------
    def _check_length(self, opcode: int, length: int, offset: int) -> None:
        if opcode == 0:  # reserved; what zero-filled blocks after a power loss look like
            raise DamagedRecord(f"byte {offset}: opcode 0x00 is not a record (zero-filled or corrupt data)")
        if length > self.size:
            raise DamagedRecord(f"{_where(opcode, offset)} declares {length} bytes, more than the whole file "
                                f"({self.size})")
        if length > self.size - self._pos:
            raise EndOfFile()  # a record cut off by the end of the file: the writer stopped here
        cap = self.limits.max_chunk_bytes if opcode == Opcode.CHUNK else self.limits.max_record_bytes
        if length > cap:
            raise LimitExceeded(f"{_where(opcode, offset)} is {length} bytes, over the {_mib(cap)} limit",
                                hint=_LIMIT_HINT)

    def _data_end(self, record: DataEnd, crc_before: int | None, offset: int) -> None:
        if crc_before is not None and record.data_section_crc not in (0, crc_before):
            self.data_crc_ok = False
            self.problems.append(f"{_where(Opcode.DATA_END, offset)}: data section CRC mismatch (stored "
                                 f"{record.data_section_crc:#010x}, computed {crc_before:#010x})")
        self._summary_start = self._pos
        if self._crc is not None:
            self._crc = 0  # from here on the running CRC is the summary CRC

    def _footer(self, head: bytes, body: bytes, offset: int, crc_before: int | None) -> Footer:
        where = _where(Opcode.FOOTER, offset)
        if len(body) < 20:
            raise DamagedRecord(f"{where}: {len(body)} bytes, too short for a footer")
        summary_start, summary_offset_start, summary_crc = struct.unpack_from("<QQI", body)
        tail_bytes = self.size - self._pos
        if tail_bytes < len(MCAP_MAGIC) or self._read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            self.problems.append(f"{where} is not followed by the closing MCAP magic")
        elif tail_bytes > len(MCAP_MAGIC):
            self.problems.append(f"{tail_bytes - len(MCAP_MAGIC)} stray bytes after the closing MCAP magic")
        if self._summary_start is not None:
            # the summary CRC runs from the summary's start through the footer up to the CRC itself
            crc_so_far = None if crc_before is None else zlib.crc32(body[:16], zlib.crc32(head, crc_before))
            self._check_footer(summary_start, summary_offset_start, summary_crc, crc_so_far, offset, where)
        return Footer(summary_start=summary_start, summary_offset_start=summary_offset_start,
                      summary_crc=summary_crc)

    def _check_footer(self, summary_start: int, summary_offset_start: int, summary_crc: int,
                      crc_so_far: int | None, offset: int, where: str) -> None:
        """Readers that seek (mcap's, Foxglove) trust these fields; a sequential pass does not."""
        expected_start = self._summary_start if self._summary_start < offset else 0
        if summary_start != expected_start:
            self.problems.append(f"{where} points to the summary at byte {summary_start}, but it starts at "
                                 f"byte {expected_start}: indexed readers cannot open this file")
        if summary_offset_start != (self._summary_offsets_start or 0):
            self.problems.append(f"{where} points to the summary offsets at byte {summary_offset_start}, "
                                 f"but they start at byte {self._summary_offsets_start or 0}")
        if crc_so_far is not None and summary_crc not in (0, crc_so_far):
            self.problems.append(f"{where}: summary CRC mismatch (stored {summary_crc:#010x}, "
                                 f"computed {crc_so_far:#010x})")
