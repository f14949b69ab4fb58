"""Robot profiles and randomization in the data (issue 12, items 2-3): a profile file travels through
`record sim` into the session header, `inspect`, the dataset's episodes (robot_profile,
robot_profile_id, randomized), its sources and card; `merge` keeps each source's profile; the
format is 1.1 and 1.0 datasets still open, with the new columns null."""
from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import polars as pl
import pytest

from phypush_cli.data import main as data_main
from phypush_data.convert.build import convert
from phypush_data.convert.config import ConvertConfig, Smoothing
from phypush_data.dataset import FORMAT_VERSION, merge, open_dataset
from phypush_data.recording import read_recording
from phypush_data.recording.inspect import describe_recording
from phypush_data.robot.profile import default_profile, load_profile, save_profile
from phypush_data.robot.randomization import load_randomization

GOLDEN = Path(__file__).resolve().parents[1] / "golden" / "dataset-v1.0"
LAB = dataclasses.replace(default_profile().replace(joint_damping_nms_per_rad=[5.0] * 7, speed_scale=0.985),
                          name="lab_b_panda", fitted_on={"conditions": ["cube_0.498_rubber"]})


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Two `record sim` runs through the CLI: a lab's profile file, and the randomized default."""
    root = tmp_path_factory.mktemp("profiles")
    profile_path = save_profile(LAB, root / "lab_b.toml")
    common = ["--n", "3", "--seed", "4", "--no-progress", "--workers", "1"]
    assert data_main(["record", "sim", "--out", str(root / "lab"), "--profile", str(profile_path), *common]) == 0
    assert data_main(["record", "sim", "--out", str(root / "dr"), "--randomize", "default", *common]) == 0
    datasets = {}
    for name in ("lab", "dr"):
        # the legacy smoothing (sim 1, real 3) of the golden 1.0 dataset, so they can be merged with it
        convert([root / name], root / f"ds-{name}", workers=1, config=ConvertConfig(smoothing=Smoothing(1, 3)))
        datasets[name] = root / f"ds-{name}"
    return root, datasets


def _episodes(path: Path) -> pl.DataFrame:
    return open_dataset(path).episodes().collect().sort("push_id")


def test_a_profile_file_travels_to_the_header_and_the_episode_columns(runs):
    root, datasets = runs
    read = load_profile(root / "lab_b.toml")
    session = read_recording(root / "lab" / "shard-00000.mcap").session
    stored = json.loads(session.settings["sim"])["generation"]["push"]["profile"]
    assert stored == read.to_dict() and "randomization" not in json.loads(session.settings["sim"])["generation"]["push"]
    eps = _episodes(datasets["lab"])
    assert eps.height == 3
    assert eps["robot_profile"].to_list() == ["lab_b_panda"] * 3
    assert eps["robot_profile_id"].to_list() == [read.content_id()] * 3 == [LAB.content_id()] * 3
    assert eps["randomized"].null_count() == 3  # simulated at the profile: nothing drawn
    ds = open_dataset(datasets["lab"])
    assert ds.format_version == FORMAT_VERSION == "1.2.0"
    (source,) = ds.info["sources"]
    assert source["robot_profile"] == {"name": "lab_b_panda", "id": LAB.content_id(),
                                       "values": {k: list(v) if isinstance(v, tuple) else v for k, v in LAB.values}}
    assert "randomization" not in source
    card = (datasets["lab"] / "README.md").read_text()
    assert f"`lab_b_panda` (id {LAB.content_id()}, 1 recordings, not randomized)" in card
    feature = ds.info["tables"]["episodes"]["features"]["randomized"]
    assert feature["dtype"] == "list<struct<name: string, value: double, unit: string>>"


def test_randomized_draws_travel_from_each_header_to_its_episode(runs):
    root, datasets = runs
    pushes = read_recording(root / "dr" / "shard-00000.mcap").pushes
    eps = _episodes(datasets["dr"])
    assert eps["robot_profile"].to_list() == ["franka_panda_default"] * 3
    assert eps["robot_profile_id"].to_list() == [default_profile().content_id()] * 3
    for push, drawn in zip(pushes, eps["randomized"].to_list()):
        assert drawn == [{"name": v.name, "value": v.value, "unit": v.unit} for v in push.header.randomized]
        names = [d["name"] for d in drawn]
        assert "cube_edge_m" in names and "joint_damping_nms_per_rad[6]" in names and "speed_scale" in names
        edge = next(d["value"] for d in drawn if d["name"] == "cube_edge_m")
        assert push.header.geometry.size_m == (edge,) * 3 and 0.14 <= edge <= 0.16
    assert [e[0] for e in eps["object_size_m"].to_list()] != [0.15] * 3
    (source,) = open_dataset(datasets["dr"]).info["sources"]
    r = load_randomization("default")
    assert source["randomization"] == {"name": r.name, "id": r.content_id(), "sensor_noise": True}
    assert f"randomized with {r.name} ({r.content_id()})" in (datasets["dr"] / "README.md").read_text()


def test_inspect_shows_the_profile_and_whether_it_is_randomized(runs, capsys):
    root, _ = runs
    plain = describe_recording(root / "lab" / "shard-00000.mcap")
    assert plain["session"]["robot_profile"] == {"name": "lab_b_panda", "id": LAB.content_id()}
    assert plain["session"]["randomization"] is None and plain["session"]["randomized_pushes"] == 0
    dr = describe_recording(root / "dr" / "shard-00000.mcap")
    assert dr["session"]["randomization"]["name"] == "franka_panda_default_randomization"
    assert dr["session"]["randomized_pushes"] == 3 and dr["push_list"][0]["randomized"]
    assert data_main(["inspect", str(root / "dr" / "shard-00000.mcap")]) == 0
    out = capsys.readouterr().out
    assert (f"robot profile franka_panda_default (id {default_profile().content_id()}), randomized with "
            "franka_panda_default_randomization") in out
    assert data_main(["inspect", str(root / "lab" / "shard-00000.mcap")]) == 0
    assert f"robot profile lab_b_panda (id {LAB.content_id()}), not randomized" in capsys.readouterr().out


def test_merge_keeps_one_profile_per_source_and_opens_1_0_datasets(runs, tmp_path):
    _, datasets = runs
    golden = tmp_path / "golden"
    shutil.copytree(GOLDEN, golden)
    report = merge([datasets["lab"], datasets["dr"], golden], tmp_path / "merged", license="CC0-1.0")
    ds = open_dataset(tmp_path / "merged")
    profiles = [s.get("robot_profile", {}).get("name") for s in ds.info["sources"]]
    assert profiles == ["lab_b_panda", "franka_panda_default", None, None]  # golden: real + old sim
    assert ds.info["sources"][0]["robot_profile"]["values"]["speed_scale"] == 0.985
    eps = ds.episodes().collect()
    by = dict(eps.group_by("robot_profile").len().iter_rows())
    assert by == {"lab_b_panda": 3, "franka_panda_default": 3, None: 10}
    old = eps.filter(pl.col("origin_dataset_id") == report.inputs[2]["content_id"])
    assert old["robot_profile_id"].null_count() == old["randomized"].null_count() == old.height == 10
    inputs = ds.info["history"][-1]["inputs"]
    assert [i["robot_profiles"] for i in inputs] == [[{"name": "lab_b_panda", "id": LAB.content_id()}],
                                                     [{"name": "franka_panda_default",
                                                       "id": default_profile().content_id()}], []]
    card = (tmp_path / "merged" / "README.md").read_text()
    assert "`lab_b_panda`" in card and "`franka_panda_default`" in card


def test_the_golden_1_0_dataset_reads_the_new_columns_as_nulls():
    ds = open_dataset(GOLDEN)
    assert ds.format_version.startswith("1.0")
    eps = ds.episodes().collect()
    for name in ("robot_profile", "robot_profile_id", "randomized"):
        assert eps[name].null_count() == eps.height == 10
    assert eps.schema["randomized"] == pl.List(pl.Struct({"name": pl.String, "value": pl.Float64, "unit": pl.String}))


def test_header_values_round_trip_in_order_and_files_without_them_read_empty(tmp_path):
    from phypush_data.recording import Recorder
    from phypush_data.recording.codec import header_from_pb, header_to_pb
    from phypush_data.records import NamedValue
    from factories import ee_samples, header, session

    values = (NamedValue("speed_scale", 0.98, "1"), NamedValue("joint_damping_nms_per_rad[2]", 4.5, "N*m*s/rad"),
              NamedValue("cube_edge_m", 0.1432, "m"))
    drawn = dataclasses.replace(header(0), randomized=values)
    assert header_from_pb(header_to_pb(drawn)) == drawn
    assert header_to_pb(header(1)).SerializeToString() == header_to_pb(
        dataclasses.replace(header(1), randomized=())).SerializeToString()  # no field 11: as a 1.0 writer
    old = dataclasses.replace(session(), format_version="1.0")
    with Recorder(tmp_path / "r.mcap", old) as rec:
        for push_id, h in ((0, drawn), (1, header(1))):
            with rec.push(h, t_start_ns=push_id * 10**10) as w:
                w.add_ee(ee_samples(50, push_id * 10**10))
    pushes = read_recording(tmp_path / "r.mcap").pushes
    assert pushes[0].header.randomized == values and pushes[1].header.randomized == ()
