"""croissant.json: the dataset described in Croissant 1.1 (MLCommons JSON-LD) for dataset catalogues.

Written by ``assembly.finish`` into the staged folder after info.json, before the manifest, so it
is checksummed like every other file. It is built from info.json alone (plus the sha256 of
single-file tables), so the same dataset always gives the same bytes:

- ``distribution``: each table is a ``cr:FileObject`` (one file, with its sha256) or a
  ``cr:FileSet`` (``includes`` glob of its chunk files; the manifest holds their checksums);
- ``recordSet``: ``episodes``, ``samples``, ``windows`` with one ``cr:Field`` per column (data type,
  ``isArray``/``arrayShape`` for list columns, unit and frame in the description), and ``splits``
  (``cr:Split``) that ``episodes/split`` references; the split rule is in its description;
- ``license``, ``citeAs``, ``creator`` from info.json (a dataset without a licence says so).
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Mapping

from phypush_data.dataset import manifest
from phypush_data.dataset.format import write_text

CROISSANT_PATH = "croissant.json"
CONFORMS_TO = "http://mlcommons.org/croissant/1.1"
PARQUET = "application/x-parquet"
# The Croissant 1.1 context (as the MLCommons reference datasets spell it)
CONTEXT: dict[str, Any] = {
    "@language": "en", "@vocab": "https://schema.org/", "arrayShape": "cr:arrayShape", "citeAs": "cr:citeAs",
    "column": "cr:column", "conformsTo": "dct:conformsTo", "containedIn": "cr:containedIn",
    "cr": "http://mlcommons.org/croissant/", "data": {"@id": "cr:data", "@type": "@json"},
    "dataType": {"@id": "cr:dataType", "@type": "@vocab"}, "dct": "http://purl.org/dc/terms/",
    "equivalentProperty": "cr:equivalentProperty", "rai": "http://mlcommons.org/croissant/RAI/",
    "samplingRate": "cr:samplingRate",
    "examples": {"@id": "cr:examples", "@type": "@json"}, "extract": "cr:extract", "field": "cr:field",
    "fileProperty": "cr:fileProperty", "fileObject": "cr:fileObject", "fileSet": "cr:fileSet",
    "format": "cr:format", "includes": "cr:includes", "isArray": "cr:isArray",
    "isLiveDataset": "cr:isLiveDataset", "jsonPath": "cr:jsonPath", "key": "cr:key", "md5": "cr:md5",
    "parentField": "cr:parentField", "path": "cr:path", "recordSet": "cr:recordSet", "references": "cr:references",
    "regex": "cr:regex", "repeated": "cr:repeated", "replace": "cr:replace", "sc": "https://schema.org/",
    "separator": "cr:separator", "source": "cr:source", "subField": "cr:subField", "transform": "cr:transform"}
# Arrow type names as format.Column.describe() writes them → Croissant data types
DATA_TYPES = {"string": "sc:Text", "large_string": "sc:Text", "bool": "sc:Boolean", "double": "cr:Float64",
              "float": "cr:Float32", "int64": "cr:Int64", "int32": "cr:Int32", "int16": "cr:Int16",
              "int8": "cr:Int8", "uint64": "cr:UInt64", "uint32": "cr:UInt32"}
SPLIT_URLS = {"train": "cr:TrainingSplit", "val": "cr:ValidationSplit", "test": "cr:TestSplit"}
TABLE_TEXT = {"episodes": "One record per push: labels (mass, friction), provenance, quality flags, domain, split.",
              "samples": "One record per sample at the recorded rate (simulation-only signals are null for real data).",
              "windows": "One record per valid push: the model's input window and the aligned physics windows; "
                         "join on episode_id with episodes for labels and split."}


def _field(table: str, name: str, feature: Mapping[str, Any], source: dict[str, Any]) -> dict[str, Any]:
    dtype, shape = str(feature.get("dtype", "")), list(feature.get("shape") or [1])
    is_list = dtype.startswith("list<")
    base = dtype[5:-1] if is_list else dtype
    text = str(feature.get("description") or name)
    extras = [f"unit: {feature['unit']}" if feature.get("unit") else "",
              f"frame: {feature['frame']}" if feature.get("frame") else "",
              "may be null" if feature.get("nullable") else ""]
    if any(extras):
        text += " [" + "; ".join(e for e in extras if e) + "]"
    out: dict[str, Any] = {"@type": "cr:Field", "@id": f"{table}/{name}", "name": name, "description": text,
                           "dataType": DATA_TYPES.get(base, "sc:Text"),
                           "source": {**source, "extract": {"column": name}}}
    if is_list or shape != [1]:
        out["isArray"] = True
        out["arrayShape"] = str(shape[0]) if shape and shape[0] > 0 else "-1"
    return out


def _distribution(root: Path, table: str, files: list[str], known: Mapping[str, str]) -> tuple[dict, dict]:
    """(distribution entry, the RecordSet source that reads it)."""
    if len(files) == 1:
        rel = files[0]
        digest = known.get(rel) or manifest.sha256_file(root / rel)
        return ({"@type": "cr:FileObject", "@id": f"{table}-file", "name": f"{table}-file",
                 "description": f"The {table} table (Parquet).", "contentUrl": rel, "encodingFormat": PARQUET,
                 "sha256": digest}, {"fileObject": {"@id": f"{table}-file"}})
    folder = files[0].split("/chunk-")[0] if files else table
    return ({"@type": "cr:FileSet", "@id": f"{table}-files", "name": f"{table}-files",
             "description": f"The {table} table: {len(files)} Parquet file(s); sha256 of each in manifest.sha256.",
             "encodingFormat": PARQUET, "includes": f"{folder}/chunk-*/file-*.parquet"},
            {"fileSet": {"@id": f"{table}-files"}})


def _split_text(rules: Mapping[str, Any]) -> str:
    if not rules:
        return "Splits of the dataset."
    return ("Splits, assigned by a documented rule (meta/info.json 'splits'): "
            + json.dumps(rules, sort_keys=True, ensure_ascii=False))


def document(root: str | Path, info: Mapping[str, Any], *, known: Mapping[str, str] | None = None) -> dict[str, Any]:
    """The Croissant JSON-LD of the dataset at ``root`` described by ``info``."""
    root, known = Path(root), dict(known or {})
    name = str(info.get("name") or root.name)
    licence = info.get("license") or "unspecified"
    counts = info.get("counts", {})
    creators = info.get("creator") or sorted({str(s.get("lab")) for s in info.get("sources", []) if s.get("lab")})
    creators = [creators] if isinstance(creators, str) else list(creators)
    cite = info.get("citation") or (f"{name}: PhyPush single-push mass/friction dataset "
                                    f"(format {info.get('format_version')}), by {', '.join(creators) or 'unknown'}.")
    doc: dict[str, Any] = {
        "@context": CONTEXT, "@type": "sc:Dataset", "conformsTo": CONFORMS_TO, "name": name,
        "description": (f"{info.get('description', '')} {counts.get('episodes', 0)} pushes, "
                        f"{counts.get('windows', 0)} windows, {counts.get('samples', 0)} samples at "
                        f"{info.get('sample_rates_hz')} Hz. Format {info.get('format')} "
                        f"{info.get('format_version')}; units and frames are in each field's description "
                        "and in meta/info.json.").strip(),
        "license": licence, "citeAs": cite,
        "creator": [{"@type": "sc:Organization", "name": c} for c in creators],
        "distribution": [], "recordSet": []}
    if licence == "unspecified":
        doc["description"] += " LICENCE NOT SPECIFIED: ask the creators before using or sharing this data."
    present = set(counts.get("episodes_by_split", {}) or SPLIT_URLS)
    split_names = [s for s in SPLIT_URLS if s in present] + sorted(present - set(SPLIT_URLS))
    doc["recordSet"].append({
        "@type": "cr:RecordSet", "@id": "splits", "name": "splits", "description": _split_text(info.get("splits", {})),
        "dataType": "cr:Split", "key": {"@id": "splits/name"},
        "field": [{"@type": "cr:Field", "@id": "splits/name", "name": "name", "description": "split name",
                   "dataType": "sc:Text"},
                  {"@type": "cr:Field", "@id": "splits/url", "name": "url", "description": "Croissant split type",
                   "dataType": "sc:URL"}],
        "data": [{"splits/name": s, "splits/url": SPLIT_URLS.get(s, f"cr:{s}")} for s in split_names]})
    for table, spec in info.get("tables", {}).items():
        files = [str(f) for f in spec.get("files", [])]
        if not files:
            continue
        dist, source = _distribution(root, table, files, known)
        doc["distribution"].append(dist)
        fields = [_field(table, n, f, source) for n, f in spec.get("features", {}).items()]
        for f in fields:
            if f["@id"] == "episodes/split":
                f["references"] = {"field": {"@id": "splits/name"}}
        record_set: dict[str, Any] = {"@type": "cr:RecordSet", "@id": table, "name": table,
                                      "description": f"{TABLE_TEXT.get(table, '')} Rows: {spec.get('rows', '')}.",
                                      "field": fields}
        if table == "episodes":
            record_set["key"] = {"@id": "episodes/episode_id"}
        doc["recordSet"].append(record_set)
    return doc


def write(staging: str | Path, info: Mapping[str, Any], *, known: Mapping[str, str] | None = None) -> dict[str, str]:
    """Write croissant.json into ``staging``; return the sha256 it computed (for the manifest)."""
    doc = document(staging, info, known=known)
    write_text(Path(staging) / CROISSANT_PATH, json.dumps(doc, indent=2, ensure_ascii=False) + "\n")
    return {d["contentUrl"]: d["sha256"] for d in doc["distribution"] if "sha256" in d}
