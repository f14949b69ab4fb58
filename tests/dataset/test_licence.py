"""Licence and provenance (issue 13, item 4): convert --license/--creator/--citation land in
info.json, the card and croissant.json; inspect warns loudly about an unlicensed dataset; merge
keeps every source's licence and refuses incompatible ones in one line."""
from __future__ import annotations

import json

import pytest

from phypush_cli.data import main
from phypush_data.convert import synthetic
from phypush_data.convert.build import convert
from phypush_data.dataset import merge, open_dataset
from phypush_data.errors import InputError

CITATION = "Lab A (2026). Single pushes of cubes on wood. doi:10.0000/example"


@pytest.fixture(scope="module")
def licensed(tmp_path_factory):
    """Three small datasets: CC-BY-4.0 with creator and citation, CC0-1.0, and unlicensed."""
    root = tmp_path_factory.mktemp("licence")
    for k, name in enumerate(("by", "cc0", "none")):
        synthetic.write_recording(root / f"{name}.mcap", range(3), seed=20 + k, lab=f"lab_{name}")
    assert main(["convert", str(root / "by.mcap"), "--out", str(root / "by"), "--workers", "1", "--no-progress",
                 "--license", "CC-BY-4.0", "--creator", "Lab A", "--citation", CITATION]) == 0
    convert([root / "cc0.mcap"], root / "cc0", workers=1, license="CC0-1.0")
    convert([root / "none.mcap"], root / "none", workers=1)
    return root


def test_convert_stores_licence_creator_and_citation_everywhere(licensed):
    ds = licensed / "by"
    info = open_dataset(ds).info
    assert (info["license"], info["creator"], info["citation"]) == ("CC-BY-4.0", "Lab A", CITATION)
    card = (ds / "README.md").read_text()
    assert "Licence: CC-BY-4.0." in card and "Creator: Lab A" in card and CITATION in card
    doc = json.loads((ds / "croissant.json").read_text())
    assert doc["license"] == "CC-BY-4.0" and doc["citeAs"] == CITATION
    assert [c["name"] for c in doc["creator"]] == ["Lab A"]


def test_appending_keeps_the_provenance_unless_given_again(licensed, tmp_path):
    import shutil

    ds = tmp_path / "by"
    shutil.copytree(licensed / "by", ds)
    synthetic.write_recording(tmp_path / "more.mcap", range(2), seed=77, lab="lab_more")
    convert([tmp_path / "more.mcap"], ds, workers=1)
    info = open_dataset(ds).info
    assert (info["license"], info["creator"], info["citation"]) == ("CC-BY-4.0", "Lab A", CITATION)


def test_inspect_warns_loudly_about_a_dataset_without_licence(licensed, capsys):
    assert main(["inspect", str(licensed / "none")]) == 0
    out = capsys.readouterr().out
    warning = [line for line in out.splitlines() if line.startswith("WARNING:")]
    assert len(warning) == 1 and "no licence" in warning[0] and "--license" in warning[0]
    assert main(["inspect", str(licensed / "none"), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["license"] == "unspecified" and d["license_specified"] is False and "no licence" in d["license_warning"]
    card = (licensed / "none" / "README.md").read_text()
    assert "No licence was given" in card


def test_inspect_of_a_licensed_dataset_has_no_warning(licensed, capsys):
    assert main(["inspect", str(licensed / "by")]) == 0
    out = capsys.readouterr().out
    assert "WARNING" not in out and "licence CC-BY-4.0" in out and "creator Lab A" in out
    assert main(["inspect", str(licensed / "by"), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["license_warning"] is None and d["creator"] == "Lab A" and d["citation"] == CITATION


def test_merge_refuses_different_licences_in_one_line(licensed, tmp_path, capsys):
    with pytest.raises(InputError, match="different licences") as err:
        merge([licensed / "by", licensed / "cc0"], tmp_path / "m")
    assert "CC-BY-4.0" in str(err.value) and "CC0-1.0" in str(err.value)
    assert not (tmp_path / "m").exists()
    code = main(["merge", str(licensed / "by"), str(licensed / "none"), "--out", str(tmp_path / "m2")])
    err_text = capsys.readouterr().err.strip()
    assert code == 2 and "\n" not in err_text and "unspecified" in err_text and "--license" in err_text
    assert not (tmp_path / "m2").exists()


def test_merge_with_license_keeps_every_sources_licence(licensed, tmp_path, capsys):
    assert main(["merge", str(licensed / "by"), str(licensed / "cc0"), str(licensed / "none"),
                 "--out", str(tmp_path / "m"), "--license", "CC-BY-4.0", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert [i["license"] for i in report["inputs"]] == ["CC-BY-4.0", "CC0-1.0", "unspecified"]
    info = open_dataset(tmp_path / "m").info
    assert info["license"] == "CC-BY-4.0"
    by_lab = {s["lab"]: s["license"] for s in info["sources"]}
    assert by_lab == {"lab_by": "CC-BY-4.0", "lab_cc0": "CC0-1.0", "lab_none": "unspecified"}
    assert [i["license"] for i in info["history"][-1]["inputs"]] == ["CC-BY-4.0", "CC0-1.0", "unspecified"]
    # merging the merge again keeps each source's own licence, not the merged one
    merge([tmp_path / "m"], tmp_path / "again")
    again = {s["lab"]: s["license"] for s in open_dataset(tmp_path / "again").info["sources"]}
    assert again == by_lab


def test_merge_of_one_licence_keeps_it(licensed, tmp_path):
    synthetic.write_recording(tmp_path / "x.mcap", range(2), seed=55, lab="lab_x")
    convert([tmp_path / "x.mcap"], tmp_path / "by3", workers=1, license="CC-BY-4.0", creator="Lab A",
            citation=CITATION)
    merge([licensed / "by", tmp_path / "by3"], tmp_path / "m")
    info = open_dataset(tmp_path / "m").info
    assert (info["license"], info["creator"], info["citation"]) == ("CC-BY-4.0", "Lab A", CITATION)
