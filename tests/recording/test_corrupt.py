"""Corrupt recordings: inspect, doctor and doctor --recover report and salvage, never a traceback.

Every damaged file is a good one (written by the Recorder) with bytes changed. A closed file has
push k in the chunk after the session's chunk, so damage in push k's chunk keeps pushes 0..k-1.
"""
from __future__ import annotations

import json
import random
import struct
import time
from pathlib import Path

import numpy as np
import pytest

from factories import write_pushes
from phypush_cli.data import main as data_main
from phypush_data.errors import PhyPushError
from phypush_data.recording import read_recording
from phypush_data.recording.doctor import recover

CHUNK, MESSAGE_INDEX, CHUNK_INDEX, FOOTER = 0x06, 0x07, 0x08, 0x02
CHUNK_NAME_AT = 32  # a chunk's compression name: after start, end, size (8 bytes each), CRC and name length (4)
CHUNK_DATA_LENGTH_AT = 36  # then the 8-byte length of the compressed data, then the data
N_PUSHES = 4


def records(data: bytes) -> list[tuple[int, int, int]]:
    """(offset, opcode, length) of each top-level record of an intact file."""
    out, offset = [], 8
    while offset < len(data) - 8:
        opcode, length = data[offset], struct.unpack_from("<Q", data, offset + 1)[0]
        out.append((offset, opcode, length))
        offset += 9 + length
    return out


def offsets_of(data: bytes, opcode: int) -> list[int]:
    return [o for o, op, _ in records(data) if op == opcode]


@pytest.fixture(scope="module")
def good(tmp_path_factory) -> bytes:
    path = tmp_path_factory.mktemp("good") / "good.mcap"
    write_pushes(path, N_PUSHES)
    return path.read_bytes()


def _flip(data: bytes, at: int, mask: int = 0x5A) -> bytes:
    b = bytearray(data)
    b[at] ^= mask
    return bytes(b)


def _put_u64(data: bytes, at: int, value: int) -> bytes:
    b = bytearray(data)
    struct.pack_into("<Q", b, at, value)
    return bytes(b)


def _push_chunk(data: bytes, push_id: int) -> int:
    return offsets_of(data, CHUNK)[1 + push_id]  # chunk 0 holds the session


def _open_file(data: bytes) -> bytes:
    """The same file cut off before the last push's chunk (no summary: the streaming path)."""
    return data[:_push_chunk(data, N_PUSHES - 1)]


# name -> (damage, pushes kept). Each failed on the code before the bounded reader with the
# exception named, or silently reported the file as healthy.
CASES = {
    "zstd_frame_flip": (lambda d: _flip(d, _push_chunk(d, 2) + 9 + CHUNK_DATA_LENGTH_AT + 8), [0, 1]),  # ZstdError
    "flip_inside_chunk": (lambda d: _flip(d, _push_chunk(d, 2) + 9 + 48 + 500), [0, 1]),  # CRC mismatch
    # UnicodeDecodeError
    "compression_name": (lambda d: _flip(d, _push_chunk(d, 1) + 9 + CHUNK_NAME_AT + 1, 0xFF), [0]),
    "footer_offset": (lambda d: _put_u64(d, offsets_of(d, FOOTER)[0] + 9, 2**62), [0, 1, 2, 3]),  # OSError
    "chunk_index_offset": (lambda d: _put_u64(d, offsets_of(d, CHUNK_INDEX)[1] + 9 + 16, len(d) - 20),
                           [0, 1, 2, 3]),  # struct.error
    "record_length_2_50": (lambda d: _put_u64(d, _push_chunk(d, 1) + 1, 2**50), [0]),
    "chunk_data_length_2_50": (lambda d: _put_u64(d, _push_chunk(d, 1) + 9 + CHUNK_DATA_LENGTH_AT, 2**50),
                               [0]),  # MemoryError
    "declares_1_gib": (lambda d: _put_u64(d, _push_chunk(d, 1) + 9 + 16, 2**30), [0]),
    "open_compression_name": (lambda d: _open_file(_flip(d, _push_chunk(d, 1) + 9 + CHUNK_NAME_AT, 0xFF)), [0]),
    "open_data_length_2_50": (lambda d: _open_file(_put_u64(d, _push_chunk(d, 2) + 9 + CHUNK_DATA_LENGTH_AT,
                                                            2**50)), [0, 1]),  # MemoryError
    "open_zero_filled_tail": (lambda d: _open_file(d) + bytes(4096), [0, 1, 2]),
    "header_profile": (lambda d: _flip(d, 8 + 9 + 4 + 1, 0xFF), [0, 1, 2, 3]),  # UnicodeDecodeError in replay
}


@pytest.fixture(params=sorted(CASES))
def damaged(request, good, tmp_path) -> tuple[Path, list[int]]:
    damage, kept = CASES[request.param]
    path = tmp_path / f"{request.param}.mcap"
    path.write_bytes(damage(good))
    return path, kept


def _cli(capsys, *argv: str) -> tuple[int, str, str]:
    code = data_main(list(argv))  # a traceback would propagate out of here and fail the test
    out = capsys.readouterr()
    return code, out.out, out.err


def test_inspect_reports_damaged_with_exit_1_and_lists_the_intact_pushes(damaged, capsys):
    path, kept = damaged
    code, out, err = _cli(capsys, "inspect", str(path), "--json")
    report = json.loads(out)
    assert code == 1 and err == ""
    assert [p["push_id"] for p in report["push_list"]] == kept
    assert report["integrity"]["problems"]
    code, out, _ = _cli(capsys, "inspect", str(path))
    assert code == 1 and "integrity: DAMAGED" in out


def test_doctor_lists_problems_and_recover_keeps_every_intact_push(damaged, capsys, tmp_path, good):
    path, kept = damaged
    code, out, _ = _cli(capsys, "doctor", str(path))
    assert code == 1 and out.strip() and all(line.startswith(f"{path}: ") for line in out.splitlines())
    fixed = tmp_path / "fixed.mcap"
    code, out, _ = _cli(capsys, "doctor", str(path), "--recover", str(fixed))
    assert code == 0 and f"{len(kept)} complete push(es)" in out
    rec = read_recording(fixed)
    assert rec.integrity.ok and [p.header.push_id for p in rec.pushes] == kept
    original = tmp_path / "original.mcap"
    original.write_bytes(good)
    for a, b in zip(read_recording(original).pushes, rec.pushes):
        assert a.ee.linear_velocity_mps.tobytes() == b.ee.linear_velocity_mps.tobytes()


def test_damage_after_the_data_keeps_every_push_but_is_named(good, tmp_path):
    path = tmp_path / "bad_footer.mcap"
    path.write_bytes(CASES["footer_offset"][0](good))
    rec = read_recording(path)
    assert len(rec.pushes) == N_PUSHES and rec.integrity.summary_present and not rec.integrity.truncated
    assert any("points to the summary at byte 4611686018427387904" in p for p in rec.integrity.problems)


def test_a_file_holding_only_the_magic_is_refused_in_one_line(good, tmp_path, capsys):
    path = tmp_path / "opened.mcap"
    path.write_bytes(good[:8])  # what a crash right after opening leaves
    for argv in (["inspect", str(path)], ["doctor", str(path)],
                 ["doctor", str(path), "--recover", str(tmp_path / "fixed.mcap")]):
        code, out, err = _cli(capsys, *argv)
        assert code == 2 and out == ""
        assert err.count("\n") == 1 and f"{path}: holds only the 8-byte MCAP magic" in err
    assert not (tmp_path / "fixed.mcap").exists()


def test_damage_before_the_session_is_refused_in_one_line(good, tmp_path, capsys):
    path = tmp_path / "bad_session.mcap"
    path.write_bytes(_flip(good, offsets_of(good, CHUNK)[0] + 9 + CHUNK_NAME_AT, 0xFF))
    code, _, err = _cli(capsys, "inspect", str(path))
    assert code == 2 and err.count("\n") == 1 and "unreadable before the session info" in err


def test_inspect_of_a_folder_lists_damaged_and_unreadable_files(good, tmp_path, capsys):
    (tmp_path / "a_good.mcap").write_bytes(good)
    (tmp_path / "b_flip.mcap").write_bytes(CASES["flip_inside_chunk"][0](good))
    (tmp_path / "c_magic.mcap").write_bytes(good[:8])
    code, out, _ = _cli(capsys, "inspect", str(tmp_path), "--json")
    report = json.loads(out)
    assert code == 1 and report["pushes"] == N_PUSHES + 2
    assert report["integrity"]["damaged_files"] == [str(tmp_path / "b_flip.mcap"), str(tmp_path / "c_magic.mcap")]
    assert _cli(capsys, "inspect", str(tmp_path / "a_good.mcap"))[0] == 0


def test_convert_keeps_the_intact_pushes_of_a_damaged_file(good, tmp_path):
    from phypush_data.convert import convert

    path = tmp_path / "rec.mcap"
    path.write_bytes(CASES["compression_name"][0](good))  # closed file, push 1's chunk unreadable
    report = convert([path], tmp_path / "ds", workers=1)
    assert report.added_episodes == 1
    assert report.sources[0].status == "converted" and report.sources[0].problems


# -- seeded byte-flip loop ------------------------------------------------------------------------
FUZZ_CASES = 1500
FUZZ_BUDGET_S = 10.0


def _small_recording(path: Path) -> None:
    write_pushes(path, 3, samples_per_push=30)


def _mutate(rng: random.Random, data: bytes) -> bytes:
    b = bytearray(data)
    kind = rng.randrange(4)
    if kind == 0:  # one flipped byte anywhere
        b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
    elif kind == 1:  # a few random bytes
        for _ in range(rng.randint(2, 8)):
            b[rng.randrange(len(b))] = rng.randrange(256)
    elif kind == 2:  # a 64-bit field overwritten with an extreme value
        at = rng.randrange(8, len(b) - 8)
        struct.pack_into("<Q", b, at, rng.choice([0, 1, 2**31, 2**32 - 1, 2**50, 2**63, 2**64 - 1]))
    else:  # cut off anywhere
        del b[rng.randrange(8, len(b)):]
    return bytes(b)


def test_seeded_byte_flips_end_in_a_result_or_one_error(tmp_path):
    src = tmp_path / "small.mcap"
    _small_recording(src)
    data = src.read_bytes()
    originals = {p.header.push_id: p for p in read_recording(src).pushes}
    rng = random.Random(20240611)
    path = tmp_path / "fuzz.mcap"
    t0, cases, results = time.perf_counter(), 0, 0
    while cases < FUZZ_CASES and time.perf_counter() - t0 < FUZZ_BUDGET_S:
        blob = _mutate(rng, data)
        path.write_bytes(blob)
        check_crcs = cases % 2 == 0  # without CRCs, garbage reaches the protobuf and codec layers
        try:
            rec = read_recording(path, check_crcs=check_crcs)
        except PhyPushError as exc:
            assert "\n" not in str(exc)
        else:
            results += 1
            if check_crcs:  # what CRCs let through is what was written
                for push in rec.pushes:
                    ref = originals[push.header.push_id]
                    assert push.header == ref.header
                    assert np.array_equal(push.ee.linear_velocity_mps, ref.ee.linear_velocity_mps)
        cases += 1
    assert cases >= 300, f"only {cases} cases in {FUZZ_BUDGET_S} s"
    assert results > cases // 2  # most damage is salvaged, not refused



# -- inspect --plot writes where it is told, or refuses (issue 11, item 8) -------------------------
def test_inspect_plot_refuses_a_missing_folder_and_creates_nothing(good, tmp_path, capsys):
    path = tmp_path / "rec.mcap"
    path.write_bytes(good)
    target = tmp_path / "no" / "such" / "fig.png"
    code, out, err = _cli(capsys, "inspect", str(path), "--plot", str(target))
    assert code == 2 and out == "" and err.count("\n") == 1
    assert f"{target}: --plot: folder {target.parent} does not exist" in err
    assert not (tmp_path / "no").exists()


def test_inspect_plot_says_where_the_figure_went(good, tmp_path, capsys, monkeypatch):
    path = tmp_path / "rec.mcap"
    path.write_bytes(good)
    monkeypatch.chdir(tmp_path)
    code, out, _ = _cli(capsys, "inspect", str(path), "--plot", "fig.png")
    assert code == 0 and (tmp_path / "fig.png").stat().st_size > 0
    assert out.splitlines()[-1] == f"wrote figure {tmp_path / 'fig.png'}"
    code, out, _ = _cli(capsys, "inspect", str(path), "--plot", "fig2.png", "--json")
    assert code == 0 and json.loads(out)["plot"] == str(tmp_path / "fig2.png")


def test_inspect_plot_of_a_damaged_file_draws_its_intact_pushes(good, tmp_path, capsys):
    path = tmp_path / "rec.mcap"
    path.write_bytes(CASES["header_profile"][0](CASES["flip_inside_chunk"][0](good)))
    code, out, _ = _cli(capsys, "inspect", str(path), "--plot", str(tmp_path / "fig.png"))
    assert code == 1 and "integrity: DAMAGED" in out and out.splitlines()[-1].startswith("wrote figure")
    assert (tmp_path / "fig.png").stat().st_size > 0
