"""Our files open with the plain `mcap` reader (protobuf decoder) and with `rerun mcap`."""
from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from factories import write_pushes


def test_plain_mcap_reader_decodes_everything(tmp_path):
    path = tmp_path / "r.mcap"
    write_pushes(path, 3)
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()], validate_crcs=True)
        summary = reader.get_summary()
        topics = {ch.topic for ch in summary.channels.values()}
        decoded = list(reader.iter_decoded_messages())
    assert {"/phypush/session", "/phypush/push", "/phypush/events", "/phypush/ee_state", "/phypush/sim/object",
            "/tf"} <= topics
    assert all(summary.chunk_indexes) and all(c.compression == "zstd" for c in summary.chunk_indexes)
    blocks = [m for _, ch, _, m in decoded if ch.topic == "/phypush/ee_state"]
    assert len(blocks) == 3 and len(blocks[0].t_ns) == 120
    tfs = [m for _, ch, _, m in decoded if ch.topic == "/tf"]
    assert tfs and tfs[0].transforms[0].parent_frame_id == "world"


def _rerun() -> str | None:
    exe = shutil.which("rerun") or str(Path(os.sys.executable).with_name("rerun"))
    return exe if Path(exe).exists() else None


@pytest.mark.skipif(_rerun() is None, reason="rerun-sdk not installed (pip install .[replay])")
@pytest.mark.parametrize("verb", ["info", "check"])
def test_rerun_mcap_reads_our_file(tmp_path, verb):
    path = tmp_path / "r.mcap"
    write_pushes(path, 2)
    env = {**os.environ, "RERUN_ANALYTICS": "0"}
    result = subprocess.run([_rerun(), "mcap", verb, str(path)], capture_output=True, text=True, timeout=120, env=env)
    assert result.returncode == 0, result.stderr
    assert "/phypush/ee_state" in result.stdout
