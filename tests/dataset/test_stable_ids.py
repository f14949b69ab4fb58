"""Stable identity (issue 13, item 1): episode ids from what defines a push, not from the bytes of
its recording; splits by a documented grouping rule; a content id that changes only with the
content; format 1.2 with 1.0 datasets still opening and appending under their old id rule."""
from __future__ import annotations

import hashlib
import json
import re
import shutil
from pathlib import Path

import polars as pl
import pytest

from phypush_data.convert import synthetic
from phypush_data.convert.build import convert
from phypush_data.convert.config import ConvertConfig, Smoothing
from phypush_data.dataset import FORMAT_VERSION, open_dataset
from phypush_data.dataset.manifest import content_id, verify
from phypush_data.dataset.splits import SplitRules, assign
from phypush_data.errors import InputError
from phypush_data.recording import doctor, writer
from phypush_data.records import Source
from phypush_data.sim import generate as sim_generate
from phypush_data.sim.generate import GenerateConfig, generate

GOLDEN = Path(__file__).resolve().parents[1] / "golden" / "dataset-v1.0"
SIM_ID = re.compile(r"^sim-[0-9a-f]{16}-\d{6}$")
REAL_ID = re.compile(r"^real-[0-9a-f]{16}-\d{6}$")
LEGACY_ID = re.compile(r"^[0-9a-f]{16}-\d{6}$")


def _as_version(monkeypatch, version: str) -> None:
    """Record as if another phypush build wrote the files: the session header's software
    version, the MCAP library string and the versions block of settings["sim"] all change."""
    monkeypatch.setattr(writer, "__version__", version)
    monkeypatch.setattr(sim_generate, "_provenance", lambda: {"mujoco": "x", "numpy": "y", "phypush": version})


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _ids_and_splits(ds: Path) -> dict[str, str]:
    eps = open_dataset(ds).episodes().select("episode_id", "split").collect()
    return dict(zip(eps["episode_id"].to_list(), eps["split"].to_list()))


@pytest.fixture(scope="module")
def sim_twice(tmp_path_factory):
    """The same `record sim` run (6 pushes, 2 shards) recorded by two software versions, converted."""
    root = tmp_path_factory.mktemp("stable")
    mp = pytest.MonkeyPatch()
    try:
        for version in ("0.9.0", "7.7.7-other-lab"):
            _as_version(mp, version)
            generate(root / f"rec-{version}", GenerateConfig(n_pushes=6, seed=42, shard_size=3), workers=1)
            convert([root / f"rec-{version}"], root / f"ds-{version}", workers=1)
    finally:
        mp.undo()
    return root


def test_rerecorded_sim_with_another_software_version_keeps_ids_splits_and_content_id(sim_twice):
    a, b = sim_twice / "rec-0.9.0", sim_twice / "rec-7.7.7-other-lab"
    assert _sha(a / "shard-00000.mcap") != _sha(b / "shard-00000.mcap")  # the bytes differ
    ids_a, ids_b = _ids_and_splits(sim_twice / "ds-0.9.0"), _ids_and_splits(sim_twice / "ds-7.7.7-other-lab")
    assert ids_a == ids_b and len(ids_a) == 6
    assert all(SIM_ID.match(e) for e in ids_a)
    assert len({e.split("-")[1] for e in ids_a}) == 1  # one run hash across both shards
    assert content_id(sim_twice / "ds-0.9.0") == content_id(sim_twice / "ds-7.7.7-other-lab")
    info = open_dataset(sim_twice / "ds-0.9.0").info
    assert info["format_version"] == FORMAT_VERSION == "1.2.0" and info["episode_id_rule"] == "stable-1"
    assert (sim_twice / "ds-0.9.0" / "meta" / "content.sha256").is_file()
    verify(sim_twice / "ds-0.9.0")


def test_sim_ids_change_with_what_defines_the_push(sim_twice, tmp_path):
    generate(tmp_path / "other", GenerateConfig(n_pushes=2, seed=43, shard_size=3), workers=1)
    convert([tmp_path / "other"], tmp_path / "ds", workers=1)
    other = set(_ids_and_splits(tmp_path / "ds"))
    assert other.isdisjoint(_ids_and_splits(sim_twice / "ds-0.9.0"))  # another seed: other pushes


def _real_session(path: Path, *, lab: str = "lab_r", **kw) -> Path:
    return synthetic.write_recording(path, range(4), seed=3, source=Source.REAL, lab=lab, n_samples=160,
                                     mass_kg=1.0, mu=0.3, **kw)


def test_real_ids_come_from_lab_session_and_push_not_bytes(tmp_path, monkeypatch):
    _as_version(monkeypatch, "1.0.0")
    _real_session(tmp_path / "a" / "session.mcap")
    _as_version(monkeypatch, "2.0.0")
    _real_session(tmp_path / "b" / "renamed.mcap")  # another build and another file name
    assert _sha(tmp_path / "a" / "session.mcap") != _sha(tmp_path / "b" / "renamed.mcap")
    convert([tmp_path / "a"], tmp_path / "ds-a", workers=1)
    convert([tmp_path / "b"], tmp_path / "ds-b", workers=1)
    ids_a = _ids_and_splits(tmp_path / "ds-a")
    assert ids_a == _ids_and_splits(tmp_path / "ds-b") and all(REAL_ID.match(e) for e in ids_a)
    assert content_id(tmp_path / "ds-a") == content_id(tmp_path / "ds-b")
    _real_session(tmp_path / "c" / "session.mcap", lab="lab_other")  # another lab's session
    convert([tmp_path / "c"], tmp_path / "ds-c", workers=1)
    assert set(_ids_and_splits(tmp_path / "ds-c")).isdisjoint(ids_a)


def test_doctor_recover_then_convert_keeps_ids_and_content_id(sim_twice, tmp_path, monkeypatch):
    rec = tmp_path / "rec"
    rec.mkdir()
    for shard in sorted((sim_twice / "rec-0.9.0").glob("*.mcap")):
        _as_version(monkeypatch, "3.0.0-recovering-build")
        doctor.recover(shard, rec / shard.name)
        assert _sha(rec / shard.name) != _sha(shard)
    convert([rec], tmp_path / "ds", workers=1)
    assert _ids_and_splits(tmp_path / "ds") == _ids_and_splits(sim_twice / "ds-0.9.0")
    assert content_id(tmp_path / "ds") == content_id(sim_twice / "ds-0.9.0")


def test_a_truncated_recording_recovers_with_the_ids_of_its_pushes(tmp_path):
    whole = _real_session(tmp_path / "whole" / "s.mcap")
    convert([whole], tmp_path / "ds-whole", workers=1)
    damaged = tmp_path / "damaged.mcap"
    data = whole.read_bytes()
    damaged.write_bytes(data[: len(data) * 2 // 3])  # killed writer: footer and the last pushes lost
    (tmp_path / "rec").mkdir()
    doctor.recover(damaged, tmp_path / "rec" / "s.mcap")
    convert([tmp_path / "rec"], tmp_path / "ds-rec", workers=1)
    rec_ids = _ids_and_splits(tmp_path / "ds-rec")
    assert rec_ids and set(rec_ids) < set(_ids_and_splits(tmp_path / "ds-whole"))


def test_the_same_pushes_twice_in_one_dataset_are_refused(tmp_path, monkeypatch):
    _real_session(tmp_path / "a.mcap")
    _as_version(monkeypatch, "9.0.0")
    _real_session(tmp_path / "b.mcap")
    with pytest.raises(InputError, match="already in the dataset from a.mcap"):
        convert([tmp_path / "a.mcap", tmp_path / "b.mcap"], tmp_path / "ds", workers=1)
    assert not (tmp_path / "ds").exists()
    convert([tmp_path / "a.mcap"], tmp_path / "ds", workers=1)
    with pytest.raises(InputError, match="the same push recorded twice"):
        convert([tmp_path / "b.mcap"], tmp_path / "ds", workers=1)  # nor when appending


def test_real_pushes_of_one_condition_always_share_a_split(tmp_path):
    folder = tmp_path / "real"
    for k in range(12):  # 12 conditions (mass), 4 pushes each, in two sessions per condition
        for half in range(2):
            synthetic.write_recording(folder / f"m{k}-{half}.mcap", range(half * 2, half * 2 + 2), seed=k,
                                      source=Source.REAL, lab="lab_r", n_samples=160, mass_kg=0.3 + 0.1 * k,
                                      mu=0.3)
    rules = SplitRules(test_only_sources=(), train=0.5, val=0.25, test=0.25)
    convert([folder], tmp_path / "ds", workers=1, config=ConvertConfig(splits=rules))
    eps = open_dataset(tmp_path / "ds").episodes().select("object", "mass_kg", "surface", "split").collect()
    per = eps.group_by("object", "mass_kg", "surface").agg(pl.col("split").n_unique().alias("n"), pl.len())
    assert per.height == 12 and per["n"].max() == 1 and per["len"].min() == 4
    assert eps["split"].n_unique() > 1  # the conditions themselves are spread over splits
    info = open_dataset(tmp_path / "ds").info
    assert info["splits"]["real_group_by"] == ["object", "mass_kg", "surface"]


def test_split_is_a_function_of_seed_and_group_key_only():
    df = pl.DataFrame({"episode_id": [f"real-x-{i:06d}" for i in range(40)] + ["sim-a-000001", "sim-a-000002"],
                       "source": ["real"] * 40 + ["sim"] * 2, "object": ["cube"] * 42,
                       "mass_kg": [0.5 + 0.1 * (i % 8) for i in range(40)] + [1.0, 1.0], "mu": [0.3] * 42,
                       "surface": ["wood"] * 42})
    rules = SplitRules(test_only_sources=())
    out = assign(df, rules)
    alone = assign(df.slice(0, 5), rules)  # fewer pushes: each remaining condition keeps its split
    assert out.slice(0, 5)["split"].to_list() == alone["split"].to_list()
    real = out.filter(pl.col("source") == "real")
    assert real.group_by("mass_kg").agg(pl.col("split").n_unique())["split"].max() == 1
    old = SplitRules.from_dict({k: v for k, v in rules.to_dict().items() if k != "real_group_by"}, stored=True)
    assert old.real_group_by is None  # a 1.0/1.1 dataset's stored rules keep the old grouping
    assert "real_group_by" not in old.to_dict()


def test_content_id_ignores_provenance_and_follows_content(sim_twice, tmp_path):
    src = sim_twice / "rec-0.9.0"
    base = content_id(sim_twice / "ds-0.9.0")
    convert([src], tmp_path / "renamed", workers=1, name="another-name", license="CC0-1.0", creator="Lab B")
    assert content_id(tmp_path / "renamed") == base
    text = (sim_twice / "ds-0.9.0" / "meta" / "content.sha256").read_text()
    assert "software_version" not in text and "README.md" not in text and "croissant.json" not in text
    convert([src], tmp_path / "seed7", workers=1, config=ConvertConfig(splits=SplitRules(seed=7)))
    assert content_id(tmp_path / "seed7") != base  # other splits: other content
    convert([src], tmp_path / "smooth", workers=1, config=ConvertConfig(smoothing=Smoothing(1, 1)))
    assert content_id(tmp_path / "smooth") != base


def test_a_1_0_dataset_opens_and_appends_under_its_old_id_rule(tmp_path):
    ds = tmp_path / "golden"
    shutil.copytree(GOLDEN, ds)
    before = open_dataset(ds)
    assert before.format_version == "1.0.0" and "episode_id_rule" not in before.info
    old_id, old_ids = before.content_id, set(_ids_and_splits(ds))
    assert old_id == content_id(GOLDEN)  # its id is still the manifest's hash
    synthetic.write_recording(tmp_path / "more.mcap", range(3), seed=99, lab="lab_new")
    convert([tmp_path / "more.mcap"], ds, workers=1)  # the dataset's own settings
    after = open_dataset(ds)
    ids = _ids_and_splits(ds)
    assert old_ids < set(ids) and all(LEGACY_ID.match(e) for e in ids)
    assert after.info["episode_id_rule"] == "recording-sha256" and "real_group_by" not in after.info["splits"]
    new = {e: s for e, s in ids.items() if e not in old_ids}
    assert len(new) == 3
    assert {e: s for e, s in ids.items() if e in old_ids} == _ids_and_splits(GOLDEN)  # no split moved
    verify(ds)


def test_an_unknown_id_rule_is_refused_in_one_line(sim_twice, tmp_path):
    ds = tmp_path / "ds"
    shutil.copytree(sim_twice / "ds-0.9.0", ds)
    info_path = ds / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    info["episode_id_rule"] = "mixed"  # e.g. a merge of stable-1 and recording-sha256 datasets
    info_path.write_text(json.dumps(info))
    synthetic.write_recording(tmp_path / "x.mcap", range(1), seed=5)
    with pytest.raises(Exception, match="episode_id_rule 'mixed'") as err:
        convert([tmp_path / "x.mcap"], ds, workers=1)
    assert "\n" not in str(err.value)


def test_content_id_ignores_a_reworded_column_description(sim_twice):
    from phypush_data.dataset.manifest import _info_digest

    info = open_dataset(sim_twice / "ds-0.9.0").info
    reworded = json.loads(json.dumps(info))
    reworded["tables"]["samples"]["features"]["v_ee_mps"]["description"] = "EE speed, said differently"
    reworded["software_version"] = "99.0"
    assert _info_digest(reworded) == _info_digest(info)
    reworded["tables"]["samples"]["features"]["v_ee_mps"]["unit"] = "mm/s"  # a unit is content
    assert _info_digest(reworded) != _info_digest(info)
