"""Resource limits of the MCAP reader: a file cannot make it allocate or inflate without bound.

Inputs are good recordings (written by the Recorder) with one chunk replaced or one length changed.
"""
from __future__ import annotations

import json
import struct
import subprocess
import sys
import textwrap
import zlib
from pathlib import Path

import numpy as np
import pytest
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.records import Chunk

from factories import ee_samples, header, session, write_pushes
from phypush_cli.data import main as data_main
from phypush_data.errors import InputError
from phypush_data.recording import ReadLimits, Recorder, read_recording
from phypush_data.recording.limits import DEFAULT_LIMITS, MIB

REPO = Path(__file__).resolve().parents[2]
GIB = 1 << 30
CHUNK = 0x06


def _chunks(data: bytes) -> list[tuple[int, int, int]]:
    """(offset, stored length, declared uncompressed size) of each top-level chunk."""
    out, offset = [], 8
    while offset < len(data) - 8:
        opcode, length = data[offset], struct.unpack_from("<Q", data, offset + 1)[0]
        if opcode == CHUNK:
            out.append((offset, length, struct.unpack_from("<Q", data, offset + 9 + 16)[0]))
        offset += 9 + length
    return out


def _zeros_frame(n_bytes: int) -> tuple[bytes, int]:
    """A zstd frame of ``n_bytes`` zeros (1 GiB -> 32 kB) and their CRC, built 1 MiB at a time."""
    piece = bytes(MIB)
    c = zstandard.ZstdCompressor().compressobj(size=n_bytes)
    parts, crc = [], 0
    for _ in range(n_bytes // MIB):
        parts.append(c.compress(piece))
        crc = zlib.crc32(piece, crc)
    parts.append(c.flush())
    return b"".join(parts), crc


def _chunk_record(frame: bytes, *, declared: int, crc: int) -> bytes:
    b = RecordBuilder()
    Chunk(compression="zstd", data=frame, message_start_time=0, message_end_time=0, uncompressed_crc=crc,
          uncompressed_size=declared).write(b)
    return b.end()


@pytest.fixture(scope="module")
def bombs(tmp_path_factory) -> dict[str, Path]:
    """Three complete pushes, then a 32 kB zstd chunk that inflates to 1 GiB of zeros (the file is
    cut off there, so every reader path has to walk up to it)."""
    root = tmp_path_factory.mktemp("bombs")
    good = root / "good.mcap"
    write_pushes(good, 4)
    data = good.read_bytes()
    keep = data[:_chunks(data)[-1][0]]  # up to the last push's chunk
    frame, crc = _zeros_frame(GIB)
    out = {"declares_1_gib": keep + _chunk_record(frame, declared=GIB, crc=crc),
           "lies_60_kb_holds_1_gib": keep + _chunk_record(frame, declared=60_000, crc=crc)}
    paths = {}
    for name, blob in out.items():
        paths[name] = root / f"{name}.mcap"
        paths[name].write_bytes(blob)
    return paths


MEASURE = textwrap.dedent("""
    import json, resource, sys, time
    from phypush_data.recording import read_recording
    before_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    rec = read_recording(sys.argv[1])
    print(json.dumps({"seconds": time.perf_counter() - t0, "pushes": len(rec.pushes),
                      "rss_growth_kib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before_kib,
                      "problems": list(rec.integrity.problems)}))
""")


@pytest.mark.parametrize("name,problem", [("declares_1_gib", "declares 1073741824 bytes uncompressed, over the "
                                                             "64 MiB limit"),
                                          ("lies_60_kb_holds_1_gib", "declares 60000 bytes uncompressed but holds "
                                                                     "more than 60000")])
def test_a_chunk_that_inflates_to_1_gib_is_refused_fast_in_bounded_memory(bombs, name, problem):
    path = bombs[name]
    assert path.stat().st_size < 200_000  # 32 kB of zstd asks for 1 GiB
    result = subprocess.run([sys.executable, "-c", MEASURE, str(path)], capture_output=True, text=True,
                            timeout=60, cwd=REPO)
    assert result.returncode == 0, result.stderr
    got = json.loads(result.stdout)
    assert got["seconds"] < 10 and got["rss_growth_kib"] < 200 * 1024, got
    assert got["pushes"] == 3  # every push before the bad chunk is kept
    assert any(problem in p for p in got["problems"]), got["problems"]


def test_the_cli_reports_and_salvages_the_inflating_chunk(bombs, tmp_path, capsys):
    path = bombs["declares_1_gib"]
    assert data_main(["inspect", str(path)]) == 1
    out = capsys.readouterr().out
    assert "integrity: DAMAGED" in out and "--max-chunk-mib" in out
    assert data_main(["doctor", str(path), "--recover", str(tmp_path / "fixed.mcap")]) == 0
    assert len(read_recording(tmp_path / "fixed.mcap").pushes) == 3


@pytest.mark.parametrize("field_at,what", [(1, "more than the whole file"),  # the record's own length
                                           (9 + 36, "runs past the record")])  # the chunk's data length
def test_absurd_length_fields_are_damage_not_memory_errors(tmp_path, field_at, what):
    path = tmp_path / "r.mcap"
    write_pushes(path, 3)
    data = bytearray(path.read_bytes())
    struct.pack_into("<Q", data, _chunks(bytes(data))[2][0] + field_at, 2**50)  # push 1's chunk
    path.write_bytes(bytes(data))
    rec = read_recording(path)
    assert [p.header.push_id for p in rec.pushes] == [0]
    assert any(what in p and "1125899906842624" in p for p in rec.integrity.problems)


def test_defaults_leave_a_wide_margin_over_real_recordings():
    data = (REPO / "recordings" / "sample_sim.mcap").read_bytes()
    chunks = _chunks(data)
    assert max(length for _, length, _ in chunks) * 1000 < DEFAULT_LIMITS.max_chunk_bytes
    assert max(size for *_, size in chunks) * 1000 < DEFAULT_LIMITS.max_decompressed_bytes
    inflation = sum(size for *_, size in chunks) / len(data)
    assert inflation * 10 < DEFAULT_LIMITS.max_inflation
    assert len(read_recording(REPO / "recordings" / "sample_sim.mcap").pushes) == 6


def _big_push_file(path: Path) -> None:
    """Push 0 small; push 1 one ~2 MB block (8000 samples: a 1 kHz push of 8 s), in a ~2 MB chunk."""
    with Recorder(path, session()) as rec:
        with rec.push(header(0), t_start_ns=0) as push:
            push.add_ee(ee_samples(100))
        with rec.push(header(1), t_start_ns=10**10) as push:
            push.add_ee(ee_samples(8000, 10**10, rng=np.random.default_rng(3)))


def test_limits_can_be_lowered_and_raised(tmp_path, capsys):
    path = tmp_path / "big.mcap"
    _big_push_file(path)
    assert len(read_recording(path).pushes) == 2
    small = read_recording(path, limits=ReadLimits.with_chunk_mib(1))
    assert [p.header.push_id for p in small.pushes] == [0]
    assert any("over the 1 MiB limit" in p for p in small.integrity.problems)

    assert data_main(["inspect", str(path), "--max-chunk-mib", "1", "--json"]) == 1
    assert json.loads(capsys.readouterr().out)["pushes"] == 1
    assert data_main(["doctor", str(path), "--max-chunk-mib", "1"]) == 1
    assert "over the 1 MiB limit (raise the limit with --max-chunk-mib" in capsys.readouterr().out
    assert data_main(["inspect", str(path), "--max-chunk-mib", "4", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["pushes"] == 2
    assert data_main(["doctor", str(path), "--max-chunk-mib", "4"]) == 0


def test_the_whole_file_inflation_budget(tmp_path):
    path = tmp_path / "r.mcap"
    write_pushes(path, 4)
    tight = ReadLimits(max_decompressed_bytes=100_000, max_inflation=1)  # budget = the file size
    rec = read_recording(path, limits=tight)  # chunks of ~60 kB compress 1.7x: two fit, not three
    assert [p.header.push_id for p in rec.pushes] == [0, 1]
    assert any("would decompress to more than" in p and "1x the file size" in p for p in rec.integrity.problems)


@pytest.mark.parametrize("bad", [{"max_chunk_bytes": 0}, {"max_record_bytes": -1}, {"max_inflation": 1.5},
                                 {"max_decompressed_bytes": True}])
def test_read_limits_must_be_positive_whole_numbers(bad):
    with pytest.raises(InputError, match=f"ReadLimits.{next(iter(bad))} must be a whole number"):
        ReadLimits(**bad)


def test_max_chunk_mib_must_be_positive(tmp_path, capsys):
    path = tmp_path / "r.mcap"
    write_pushes(path, 1)
    with pytest.raises(SystemExit):
        data_main(["inspect", str(path), "--max-chunk-mib", "0"])
    assert "--max-chunk-mib" in capsys.readouterr().err
