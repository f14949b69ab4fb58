"""`record sim` holds a writer lock on its folder: concurrent runs never clash (issue 11, items 6-7).

Two runs into one folder used to share the temp name ``shard-K.mcap.tmp`` and delete each
other's temp files at startup: one died with a FileNotFoundError traceback. Now the second run is
refused with one line while the first holds the folder, and the folder ends complete and
byte-identical to a single run.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from phypush_cli.data import main as data_main
from phypush_data.sim.generate import GenerateConfig, generate
from phypush_data.sim.push import PushConfig
from phypush_data.sim.scene import ContactMode, SceneKind

N_PUSHES, SHARD_SIZE = 48, 4  # 12 shards, about a second of simulation: two runs overlap
FAST = ["--scene", "slider", "--contact", "planar", "--no-progress", "--workers", "1"]
BUSY = "another record sim is writing to"


def cli(out: Path) -> list[str]:
    return [sys.executable, "-m", "phypush_cli.data", "record", "sim", "--n", str(N_PUSHES),
            "--shard-size", str(SHARD_SIZE), "--out", str(out), *FAST]


def config() -> GenerateConfig:
    push = PushConfig(scene=SceneKind.SLIDER, contact=ContactMode.PLANAR)
    return GenerateConfig(push=push, n_pushes=N_PUSHES, seed=0, shard_size=SHARD_SIZE)


def folder_bytes(path: Path) -> dict[str, bytes]:
    return {f.name: f.read_bytes() for f in sorted(path.iterdir())}


def reference(tmp_path: Path) -> dict[str, bytes]:
    generate(tmp_path / "reference", config(), workers=1)
    return folder_bytes(tmp_path / "reference")


def test_two_concurrent_runs_do_not_clash_and_the_folder_is_complete(tmp_path):
    out = tmp_path / "sim"
    procs = [subprocess.Popen(cli(out), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    results = [(p.wait(timeout=120), *p.communicate()) for p in procs]
    for code, _, err in results:
        assert "Traceback" not in err, err
        assert code in (0, 2), err
        if code == 2:  # refused while the other run held the folder: one line, naming it
            assert err.count("\n") == 1 and BUSY in err and str(out) in err, err
    assert 0 in [code for code, _, _ in results]
    assert folder_bytes(out) == reference(tmp_path)


def test_a_run_started_while_another_writes_is_refused_with_one_line(tmp_path):
    out = tmp_path / "sim"
    second: list[subprocess.CompletedProcess] = []

    def progress(done: int, total: int) -> None:
        if not second:  # the first shard is on disk and this run is still writing the others
            second.append(subprocess.run(cli(out), capture_output=True, text=True, timeout=120))

    generate(out, config(), workers=1, progress=progress)
    refused = second[0]
    assert refused.returncode == 2, refused.stderr
    assert refused.stderr.count("\n") == 1 and BUSY in refused.stderr and "Traceback" not in refused.stderr
    assert folder_bytes(out) == reference(tmp_path)  # the refused run touched nothing


def test_a_stale_temp_file_of_a_killed_run_is_removed_and_its_shard_redone(tmp_path):
    out = tmp_path / "sim"
    generate(out, config(), workers=1)
    complete = folder_bytes(out)
    (out / "shard-00002.mcap").unlink()
    (out / "shard-00002.mcap.1a2b3c4d5e6f.tmp").write_bytes(b"partial")  # a unique temp name, as now written
    assert generate(out, config(), workers=1).shards_written == 1
    assert folder_bytes(out) == complete


def test_out_that_is_a_file_gives_one_line_and_exit_2(tmp_path, capsys):
    existing = tmp_path / "notes.txt"
    existing.write_text("not a folder\n")
    for out in (existing, existing / "sub"):
        code = data_main(["record", "sim", "--n", "2", "--out", str(out), *FAST])
        err = capsys.readouterr().err
        assert code == 2 and err.count("\n") == 1 and str(out) in err, err
    assert existing.read_text() == "not a folder\n"


def test_progress_off_a_terminal_writes_no_carriage_returns(tmp_path):
    """Progress is shown on a terminal only: a log file gets the summary line, not \\r updates."""
    command = [c for c in cli(tmp_path / "sim") if c != "--no-progress"]
    done = subprocess.run(command, capture_output=True, timeout=120)  # bytes: text mode would hide \r
    assert done.returncode == 0, done.stderr
    assert b"\r" not in done.stderr and done.stderr == b""
    assert done.stdout.startswith(f"{N_PUSHES} pushes in ".encode())


def test_a_rerun_with_other_options_names_the_option_that_changed(tmp_path, capsys):
    """Adding --randomize also changes the derived push duration: the refusal names the flag, briefly."""
    from phypush_cli.data import main

    out = tmp_path / "sim"
    assert main(["record", "sim", "--n", "2", "--out", str(out), "--no-progress"]) == 0
    capsys.readouterr()
    assert main(["record", "sim", "--n", "2", "--out", str(out), "--randomize", "default", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert "push.randomization: stored None, now 'franka_panda_default_randomization'" in err
    assert "\n" not in err and len(err) < 400
