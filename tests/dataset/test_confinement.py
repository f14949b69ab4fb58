"""Issue 11 items 2 and 3: every file a dataset names stays inside it, for readers and writers.

Hostile datasets are built from the good small dataset the way another lab could: rewrite the
table file lists of meta/info.json, plant symlinks, then "reseal" the manifest so that a checker
of the manifest's own entries alone would pass.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

import pytest

from phypush_cli.data import main
from phypush_data.convert.build import convert
from phypush_data.dataset import merge, open_dataset, verify
from phypush_data.dataset.paths import entry_problem
from phypush_data.errors import DatasetError, InputError

WINDOWS_FILE = "windows/chunk-000/file-000.parquet"
SAMPLES_FILE = "data/chunk-000/file-000.parquet"


@pytest.fixture(scope="module")
def other_dataset(small_recordings, tmp_path_factory):
    """A second lab's dataset, with rows the small dataset does not have."""
    out = tmp_path_factory.mktemp("other") / "other"
    convert([small_recordings / "lab-b.mcap"], out, workers=1)
    return out


@pytest.fixture()
def deep_copy(small_dataset, tmp_path):
    """A private copy two folders below tmp_path, so its parent and grandparent are ours to watch."""
    dst = tmp_path / "up2" / "up1" / "ds"
    shutil.copytree(small_dataset, dst)
    return dst


def _set_files(root: Path, table: str, files: list[str]) -> None:
    path = root / "meta" / "info.json"
    info = json.loads(path.read_text())
    info["tables"][table]["files"] = files
    path.write_text(json.dumps(info))


def _reseal(root: Path) -> None:
    """Rehash every manifest entry as an attacker would (following symlinks), dropping absent ones."""
    manifest = root / "manifest.sha256"
    lines = []
    for line in manifest.read_text().splitlines():
        rel = line.split("  ", 1)[1]
        if (root / rel).is_file():
            lines.append(f"{hashlib.sha256((root / rel).read_bytes()).hexdigest()}  {rel}\n")
    manifest.write_text("".join(lines))


def _snapshot(folder: Path) -> dict[str, tuple]:
    """Every entry under ``folder`` with its kind, size, mtime and (files) content hash."""
    out = {}
    for dirpath, dirs, files in os.walk(folder):
        for name in dirs + files:
            p = Path(dirpath) / name
            st = os.lstat(p)
            digest = hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() and not p.is_symlink() else ""
            out[str(p.relative_to(folder))] = (st.st_mode, st.st_size, st.st_mtime_ns, digest)
    return out


# -- the rule itself ---------------------------------------------------------------------------------
@pytest.mark.parametrize("rel", ["data/chunk-000/file-000.parquet", "README.md", "meta/info.json"])
def test_rule_accepts_plain_relative_paths(rel):
    assert entry_problem(rel) is None


@pytest.mark.parametrize("rel, problem", [
    ("../x.parquet", "'..'"), ("data/../../x.parquet", "'..'"), ("lnk/../../NAME", "'..'"),
    ("/etc/passwd", "absolute"), ("data\\chunk-000\\f.parquet", "backslash"), ("C:/x.parquet", "drive letter"),
    ("data//f.parquet", "empty"), ("./data/f.parquet", "'.'"), ("data/", "empty"), ("", "empty"),
    ("a\nb", "control"), (7, "not a path"),
])
def test_rule_refuses_escapes(rel, problem):
    assert problem in entry_problem(rel)


# -- item 3: reading ---------------------------------------------------------------------------------
@pytest.mark.parametrize("entry", ["../../../other/" + WINDOWS_FILE, "windows/../../../../other/" + WINDOWS_FILE,
                                   "ABSOLUTE"])
def test_reading_refuses_unconfined_entries(deep_copy, other_dataset, tmp_path, entry):
    shutil.copytree(other_dataset, tmp_path / "other")  # three levels above deep_copy's root
    if entry == "ABSOLUTE":
        entry = str(tmp_path / "other" / WINDOWS_FILE)
    assert (deep_copy / entry).resolve().is_file()  # the escape really lands on the other dataset
    _set_files(deep_copy, "windows", [entry])
    _reseal(deep_copy)
    with pytest.raises(DatasetError) as err:  # before: windows() returned the other dataset's rows
        open_dataset(deep_copy).windows().collect()
    assert str(deep_copy) in str(err.value) and repr(entry) in str(err.value)
    with pytest.raises(DatasetError, match="tables.windows.files"):
        verify(deep_copy)  # before: verify() checked only the manifest's entries and passed


@pytest.mark.parametrize("where", ["file", "folder"])
def test_reading_refuses_symlinks_to_another_dataset(dataset_copy, other_dataset, where):
    ds = open_dataset(dataset_copy)
    target = dataset_copy / (WINDOWS_FILE if where == "file" else "windows/chunk-000")
    shutil.rmtree(target) if target.is_dir() else target.unlink()
    target.symlink_to(other_dataset / target.relative_to(dataset_copy))
    _reseal(dataset_copy)
    with pytest.raises(DatasetError, match="symlink"):
        ds.windows()  # an open dataset re-checks at each read
    with pytest.raises(DatasetError, match="symlink") as err:
        open_dataset(dataset_copy)
    assert str(dataset_copy) in str(err.value) and WINDOWS_FILE in str(err.value)


def test_reading_refuses_a_symlinked_info_json(dataset_copy, other_dataset):
    info = dataset_copy / "meta" / "info.json"
    info.unlink()
    info.symlink_to(other_dataset / "meta" / "info.json")
    with pytest.raises(DatasetError, match="symlink"):
        open_dataset(dataset_copy)


# -- item 3: verify ----------------------------------------------------------------------------------
def test_verify_rejects_any_symlink_in_the_tree(dataset_copy, other_dataset):
    (dataset_copy / "extra").symlink_to(other_dataset, target_is_directory=True)  # old walk skipped it
    with pytest.raises(DatasetError, match="'extra' is a symlink") as err:
        verify(dataset_copy)
    assert str(dataset_copy) in str(err.value)


def test_verify_rejects_a_resealed_symlinked_data_file(dataset_copy, other_dataset):
    victim = dataset_copy / WINDOWS_FILE
    victim.unlink()
    victim.symlink_to(other_dataset / WINDOWS_FILE)
    _reseal(dataset_copy)
    with pytest.raises(DatasetError, match="symlink"):
        verify(dataset_copy)


def test_verify_rejects_a_table_file_missing_from_the_manifest(dataset_copy):
    _set_files(dataset_copy, "windows", [WINDOWS_FILE, "windows/chunk-000/file-001.parquet"])
    _reseal(dataset_copy)
    with pytest.raises(DatasetError, match="listed in meta/info.json tables.windows.files but not in manifest") as err:
        verify(dataset_copy)
    assert err.value.path == dataset_copy / "windows/chunk-000/file-001.parquet"


def test_verify_rejects_a_data_file_no_table_lists(dataset_copy):
    _set_files(dataset_copy, "windows", [])
    _reseal(dataset_copy)
    with pytest.raises(DatasetError, match="in no meta/info.json table file list") as err:
        verify(dataset_copy)
    assert err.value.path == dataset_copy / WINDOWS_FILE


def test_verify_rejects_a_hostile_manifest_entry(dataset_copy, other_dataset):
    entry = os.path.relpath(other_dataset / "README.md", dataset_copy)
    manifest = dataset_copy / "manifest.sha256"
    digest = hashlib.sha256((other_dataset / "README.md").read_bytes()).hexdigest()
    manifest.write_text(manifest.read_text() + f"{digest}  {entry}\n")
    with pytest.raises(DatasetError, match="'..'") as err:
        verify(dataset_copy)
    assert repr(entry) in str(err.value)


def test_verify_still_accepts_the_good_dataset(small_dataset):
    assert verify(small_dataset) > 0


# -- items 2 and 3: writers --------------------------------------------------------------------------
def _make_hostile(root: Path, kind: str, outside: Path) -> None:
    """Plant one kind of hostile samples entry in ``root`` (a copy of the small dataset)."""
    good = json.loads((root / "meta" / "info.json").read_text())["tables"]["samples"]["files"]
    if kind == "lnk":  # lnk/../../NAME with lnk a symlink inside the dataset (the reported case)
        (root / "lnk").symlink_to(root / "data" / "chunk-000", target_is_directory=True)
        shutil.copy(root / SAMPLES_FILE, root / "victim.parquet")  # what lnk/../../victim.parquet reads
        (root.parent / "victim.parquet").write_bytes(b"the parent's own file")  # what it would overwrite
        entry = "lnk/../../victim.parquet"
    elif kind == "dotdot":  # makes folders outside the dataset
        entry = "../../made-by-convert/file.parquet"
    elif kind == "absolute":
        entry = str(outside / "made-by-convert" / "file.parquet")
    else:  # a listed file that is a symlink to another lab's file
        (root / SAMPLES_FILE).unlink()
        (root / SAMPLES_FILE).symlink_to(outside / "theirs.parquet")
        entry = SAMPLES_FILE
    _set_files(root, "samples", [*good, entry] if entry != SAMPLES_FILE else good)
    _reseal(root)


@pytest.mark.parametrize("via", ["cli", "library"])
@pytest.mark.parametrize("kind", ["lnk", "dotdot", "absolute", "symlink"])
def test_convert_append_refuses_a_hostile_dataset(deep_copy, small_recordings, tmp_path, capsys, kind, via):
    outside = tmp_path / "outside"
    outside.mkdir()
    shutil.copy(deep_copy / SAMPLES_FILE, outside / "theirs.parquet")
    _make_hostile(deep_copy, kind, outside)
    before = _snapshot(tmp_path)
    new = str(small_recordings / "lab-b.mcap")
    if via == "cli":
        code = main(["convert", new, "--out", str(deep_copy), "--workers", "1", "--no-progress"])
        err = capsys.readouterr().err
        assert code == 2 and err.count("\n") == 1 and str(deep_copy) in err, err
    else:
        with pytest.raises(DatasetError):
            convert([new], deep_copy, workers=1)
    assert _snapshot(tmp_path) == before  # nothing created or overwritten, inside or outside


@pytest.mark.parametrize("kind", ["lnk", "dotdot", "absolute", "symlink"])
def test_merge_refuses_a_hostile_dataset(deep_copy, small_dataset, tmp_path, kind):
    outside = tmp_path / "outside"
    outside.mkdir()
    shutil.copy(deep_copy / SAMPLES_FILE, outside / "theirs.parquet")
    _make_hostile(deep_copy, kind, outside)
    before = _snapshot(tmp_path)
    with pytest.raises(DatasetError):  # before: an outside file was hard-linked in, and verified clean
        merge([small_dataset, deep_copy], tmp_path / "pooled")
    assert _snapshot(tmp_path) == before and not (tmp_path / "pooled").exists()


def test_merge_and_append_write_only_regular_files(small_dataset, small_recordings, tmp_path):
    pooled = tmp_path / "pooled"
    merge([small_dataset], pooled)
    convert([small_recordings / "lab-b.mcap"], pooled, workers=1)
    kinds = {p.relative_to(pooled).as_posix(): p.is_symlink() or not p.is_file() for p in pooled.rglob("*")
             if not p.is_dir() or p.is_symlink()}
    assert kinds and not any(kinds.values())
    assert verify(pooled) == len(kinds) - 1  # every file but the manifest itself


# -- item 8: open_dataset(version=...) blames the request, not the file --------------------------------
@pytest.mark.parametrize("version", ["banana", "1.x", "-1"])
def test_bad_requested_version_is_an_input_error(small_dataset, version):
    with pytest.raises(InputError) as err:
        open_dataset(small_dataset, version=version)
    assert f"requested format version {version!r}" in str(err.value)
    assert "info.json" not in str(err.value)


def test_describe_flags_a_hostile_file_list(dataset_copy, capsys):
    _set_files(dataset_copy, "windows", ["../../elsewhere/windows/chunk-000/file-000.parquet"])
    code = main(["inspect", str(dataset_copy)])  # before: described it as a healthy dataset
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "'..'" in err
