"""A dataset whose table files or info.json are damaged (by a crash, a disk, another lab): every
reader and writer ends in one DatasetError line, never a polars/Arrow traceback or a KeyError."""
from __future__ import annotations

import json

import pytest

from phypush_data.convert.build import convert
from phypush_data.dataset import merge, open_dataset
from phypush_data.dataset.splits import SplitRules
from phypush_data.errors import DatasetError, InputError

WINDOWS_FILE = "windows/chunk-000/file-000.parquet"
EPISODES_FILE = "meta/episodes/chunk-000/file-000.parquet"


def _truncate(path, keep: int = 100) -> None:
    path.write_bytes(path.read_bytes()[:keep])


@pytest.mark.parametrize("rel", [WINDOWS_FILE, EPISODES_FILE])
def test_reading_a_corrupt_table_is_one_line(dataset_copy, rel):
    _truncate(dataset_copy / rel)
    ds = open_dataset(dataset_copy)
    with pytest.raises(DatasetError, match="cannot read the dataset's tables") as err:
        ds.collect(ds.windows())
    assert str(dataset_copy) in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(DatasetError):
        ds.arrays()


def test_merge_and_append_name_a_corrupt_input(dataset_copy, small_recordings, small_dataset, tmp_path):
    _truncate(dataset_copy / "data/chunk-000/file-000.parquet")
    with pytest.raises(DatasetError, match="cannot read"):
        merge([dataset_copy, small_dataset], tmp_path / "merged")
    assert not (tmp_path / "merged").exists()
    with pytest.raises(DatasetError, match="cannot read"):
        convert([small_recordings / "lab-b.mcap"], dataset_copy, workers=1)


@pytest.mark.parametrize("field, value", [("window", "sixty"), ("window", {"pre_contact": 3}),
                                          ("window", {"length": -1, "pre_contact": 3}), ("tables", []),
                                          ("sources", ["x"]), ("counts", 7)])
def test_a_malformed_info_json_is_refused_on_open(dataset_copy, field, value):
    info_path = dataset_copy / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    info[field] = value
    info_path.write_text(json.dumps(info))
    with pytest.raises(DatasetError, match=field):
        open_dataset(dataset_copy)


@pytest.mark.parametrize("rules", ["x", {"fractions": [1, 2]}, {"domains": "wide"}])
def test_malformed_split_rules_are_input_errors(rules):
    with pytest.raises(InputError):
        SplitRules.from_dict(rules)
