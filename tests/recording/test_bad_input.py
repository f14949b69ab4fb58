"""Bad input: one clear line naming the file, non-zero exit, never a traceback."""
from __future__ import annotations

import subprocess
import sys

import pytest
from mcap.writer import Writer

from factories import ee_samples, header, session
from phypush_data.errors import EmptyPushError
from phypush_data.recording import Recorder


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "phypush_cli.data", *args], capture_output=True, text=True,
                          timeout=120)


def _foreign_mcap(path):
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("sensor_msgs/Imu", "ros2msg", b"float64 x")
        cid = w.register_channel("/imu", "cdr", sid)
        w.add_message(cid, log_time=1, data=b"\x00" * 8, publish_time=1)
        w.finish()


def _wrong_schema_mcap(path):
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("other.Session", "protobuf", b"")
        cid = w.register_channel("/phypush/session", "protobuf", sid)
        w.add_message(cid, log_time=1, data=b"", publish_time=1)
        w.finish()


def _empty_push_mcap(path):
    """A file whose push ended without samples (written below the recorder's own guard)."""
    with Recorder(path, session()) as rec:
        with rec.push(header(0)) as push:
            push.add_ee(ee_samples(3))
        push_writer = rec.push(header(1))
        p = push_writer.__enter__()
        p.n_ee_samples = 1  # forge: bypass the guard to produce a malformed file
        push_writer.__exit__(None, None, None)


@pytest.mark.parametrize("make,expected", [
    (lambda p: p.write_bytes(b""), "empty file"),
    (lambda p: p.write_text("step,v_y\n0,0.1\n"), "not an MCAP file"),
    (_foreign_mcap, "not a PhyPush recording"),
    (_wrong_schema_mcap, "has schema 'other.Session'"),
    (_empty_push_mcap, "push 1 has no end-effector samples"),
], ids=["empty", "not-mcap", "foreign-schema", "wrong-schema", "push-without-samples"])
@pytest.mark.parametrize("command", ["inspect", "doctor"])
def test_bad_file_gives_one_line(tmp_path, make, expected, command):
    path = tmp_path / "bad.mcap"
    make(path)
    result = _cli(command, str(path))
    assert result.returncode == 2, result
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr
    assert str(path) in lines[0] and expected in lines[0]


def test_missing_file(tmp_path):
    result = _cli("inspect", str(tmp_path / "nope.mcap"))
    assert result.returncode == 2 and "no such file" in result.stderr


def test_recorder_refuses_push_without_samples(tmp_path):
    path = tmp_path / "r.mcap"
    with Recorder(path, session()) as rec:
        with pytest.raises(EmptyPushError, match="push 0 has no end-effector samples"):
            with rec.push(header(0)):
                pass


def test_recorder_refuses_to_overwrite(tmp_path):
    path = tmp_path / "r.mcap"
    path.write_bytes(b"precious")
    with pytest.raises(Exception, match="refusing to overwrite"):
        Recorder(path, session())
    assert path.read_bytes() == b"precious"
