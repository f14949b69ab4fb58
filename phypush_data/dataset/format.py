"""The dataset format: version, table schemas (dtype, shape, unit, frame per column), info.json.

Format versions are semantic, ``MAJOR.MINOR.PATCH``:
PATCH = same data and layout (a fix in how a file is described), MINOR = fields added (older
readers ignore them, newer readers fill them with nulls when reading an older dataset),
MAJOR = data or layout changed (readers refuse it and say how to migrate).

History: 1.0.0 the first format. 1.1.0 episodes gain ``robot_profile``, ``robot_profile_id`` and
``randomized`` (the simulated robot profile and each push's domain-randomization draws); a 1.0
dataset reads with them null. 1.2.0 stable identities (issue 13), all in fields a 1.1 reader ignores:

- ``info.episode_id_rule`` names how episode ids were made. ``stable-1`` (new datasets): from what
  defines the push, never from the recording's bytes (``phypush_data.convert.tables.identity_key``), so a
  re-recording with another software version, a ``doctor --recover`` or another lab's copy of the
  same pushes gets the same ids. Absent (1.0/1.1) means ``recording-sha256``: ``<sha256[:16]>-<push>``.
  Appending to a dataset keeps the rule it was made with (ids already there never change).
- ``info.splits.real_group_by``: real pushes are split by condition (object, mass, surface) so no
  condition straddles two splits; absent (1.0/1.1) means real pushes group like the others.
- ``meta/content.sha256``: what the content id hashes (see ``manifest``): data, windows, stats and
  the content of info.json and of the episodes table, without provenance (software version,
  history, sources, names, licence, the recordings' file names and sha256s) and without the
  generated card and croissant.json. Absent (1.0/1.1): the content id is the manifest's hash.
- ``info.creator`` and ``info.citation`` (provenance; null when not given), and each source keeps
  its dataset's ``license`` through a merge.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyarrow as pa

from phypush_data.bounded import MIB, read_text_capped
from phypush_data.dataset.paths import optional_file
from phypush_data.errors import DatasetError, InputError, VersionError

FORMAT_NAME = "phypush-dataset"
FORMAT_VERSION = "1.2.0"
INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
CARD_PATH = "README.md"
MANIFEST_PATH = "manifest.sha256"
CONTENT_PATH = "meta/content.sha256"  # what the content id hashes (format 1.2)
ID_RULE_STABLE = "stable-1"  # episode ids from what defines the push (format 1.2)
ID_RULE_LEGACY = "recording-sha256"  # <recording sha256[:16]>-<push id> (formats 1.0, 1.1)
UNSPECIFIED_LICENSE = "unspecified"
EPISODES_DIR = "meta/episodes"
SAMPLES_DIR = "data"
WINDOWS_DIR = "windows"
FILES_PER_CHUNK = 1000
DEFAULT_MAX_FILE_BYTES = 100 * 1024 * 1024
MIGRATION_HINT = ("re-run `phypush-data convert` on the source recordings with this build, or install "
                  "the phypush version that wrote it (see software_version in meta/info.json)")


def software_version() -> str:
    try:
        from phypush_data.version import __version__
    except ImportError:  # pragma: no cover - the package always ships version.py
        return "0+unknown"
    return __version__


@dataclass(frozen=True)
class Column:
    """One column of a table: Arrow type plus what the numbers mean."""

    name: str
    dtype: pa.DataType
    unit: str = ""
    frame: str = ""
    description: str = ""
    nullable: bool = True

    def describe(self) -> dict[str, Any]:
        dtype, shape = _dtype_and_shape(self.dtype)
        out: dict[str, Any] = {"dtype": dtype, "shape": shape, "unit": self.unit, "frame": self.frame,
                               "nullable": self.nullable, "description": self.description}
        return out


def _dtype_and_shape(dtype: pa.DataType) -> tuple[str, list[int]]:
    if pa.types.is_fixed_size_list(dtype):
        return str(dtype.value_type), [dtype.list_size]
    if pa.types.is_list(dtype) or pa.types.is_large_list(dtype):
        return f"list<{dtype.value_type}>", [-1]
    return str(dtype), [1]


_F64, _F32, _I32, _I64, _STR, _BOOL = pa.float64(), pa.float32(), pa.int32(), pa.int64(), pa.string(), pa.bool_()
PUSH_AXIS = "push_axis (component along the push direction, world frame)"
# One value a randomized push drew (PushHeader.randomized): each row a list of these.
RANDOMIZED_TYPE = pa.list_(pa.struct([pa.field("name", _STR), pa.field("value", _F64), pa.field("unit", _STR)]))

SAMPLE_COLUMNS: tuple[Column, ...] = (
    Column("episode_id", _STR, nullable=False, description="push this sample belongs to"),
    Column("sample_index", _I32, "sample", nullable=False, description="0-based index within the push"),
    Column("t_s", _F64, "s", "time", nullable=False, description="time since the push's first sample"),
    Column("t_ns", _I64, "ns", "recording clock", nullable=False, description="timestamp in the recording"),
    Column("x_ee_m", _F64, "m", PUSH_AXIS, nullable=False,
           description="end-effector displacement along the push since the first sample"),
    Column("v_ee_mps", _F64, "m/s", PUSH_AXIS, nullable=False, description="measured end-effector velocity"),
    Column("v_ee_cmd_mps", _F64, "m/s", PUSH_AXIS, nullable=False, description="commanded end-effector velocity"),
    Column("a_ee_mps2", _F64, "m/s^2", PUSH_AXIS, nullable=False,
           description="backward difference of v_ee_mps over the nominal sample period (0 at sample 0)"),
    Column("v_obj_mps", _F64, "m/s", PUSH_AXIS, description="object CoM velocity (simulation only)"),
    Column("a_obj_mps2", _F64, "m/s^2", PUSH_AXIS,
           description="object CoM acceleration, mean over the sample period (simulation only)"),
    Column("f_push_n", _F64, "N", PUSH_AXIS, description="pusher force on the object (simulation only)"),
    Column("f_fric_n", _F64, "N", "table plane (magnitude)",
           description="magnitude of the tangential table force on the object (simulation only)"),
    Column("f_norm_n", _F64, "N", "table normal", description="table normal force magnitude (simulation only)"),
    Column("f_net_n", _F64, "N", PUSH_AXIS, description="net force on the object, = m·a (simulation only)"),
    Column("mask_newton", _BOOL, "", "", description="|a_obj_mps2| > newton threshold (null without truth)"),
    Column("mask_coulomb", _BOOL, "", "", description="|v_ee_mps| > coulomb threshold"),
)

WINDOW_SIGNALS: tuple[tuple[str, pa.DataType, str, str, str], ...] = (
    ("velocity_mps", _F32, "m/s", PUSH_AXIS, "model input: measured EE velocity, smoothed per info.window.smoothing"),
    ("a_ee_mps2", _F32, "m/s^2", PUSH_AXIS, "EE acceleration (from the unsmoothed velocity)"),
    ("v_obj_mps", _F32, "m/s", PUSH_AXIS, "object velocity (null for real data)"),
    ("a_obj_mps2", _F32, "m/s^2", PUSH_AXIS, "object acceleration (null for real data)"),
    ("f_push_n", _F32, "N", PUSH_AXIS, "pusher force (null for real data)"),
    ("f_net_n", _F32, "N", PUSH_AXIS, "net force (null for real data)"),
    ("f_fric_n", _F32, "N", "table plane (magnitude)", "tangential table force (null for real data)"),
    ("f_norm_n", _F32, "N", "table normal", "normal force (null for real data)"),
    ("mask_newton", _BOOL, "", "", "Newton mask (null for real data)"),
    ("mask_coulomb", _BOOL, "", "", "Coulomb mask"),
)
TRUTH_WINDOW_SIGNALS = ("v_obj_mps", "a_obj_mps2", "f_push_n", "f_net_n", "f_fric_n", "f_norm_n", "mask_newton")


def window_columns(length: int) -> tuple[Column, ...]:
    cols = [Column("episode_id", _STR, nullable=False, description="push this window was cut from"),
            Column("window_start", _I32, "sample", nullable=False, description="first sample of the window")]
    for name, dtype, unit, frame, text in WINDOW_SIGNALS:
        cols.append(Column(name, pa.list_(dtype, length), unit, frame, text,
                           nullable=name in TRUTH_WINDOW_SIGNALS))
    return tuple(cols)


EPISODE_COLUMNS: tuple[Column, ...] = (
    Column("episode_id", _STR, nullable=False,
           description="stable id of the push, by info.episode_id_rule: sim-<run hash>-<push_id> or "
                       "<source>-<session and push hash>-<push_id> (stable-1); "
                       "<recording sha256[:16]>-<push_id> (recording-sha256)"),
    Column("recording", _STR, nullable=False, description="source recording file name"),
    Column("recording_sha256", _STR, nullable=False, description="sha256 of the source recording"),
    Column("push_id", _I64, nullable=False, description="push id within the recording"),
    Column("origin_dataset_id", _STR, description="content id of the dataset it was merged from (null if converted here)"),
    Column("lab", _STR, nullable=False, description="who recorded it"),
    Column("source", _STR, nullable=False, description="sim | real"),
    Column("robot", _STR, nullable=False, description="robot model"),
    Column("controller", _STR, nullable=False, description="controller"),
    Column("object", _STR, nullable=False, description="object id"),
    Column("object_shape", _STR, nullable=False, description="box, cylinder, ..."),
    Column("object_size_m", pa.list_(_F64), "m", description="box: edges x, y, z; cylinder: radius, height"),
    Column("surface", _STR, nullable=False, description="surface id"),
    Column("mass_kg", _F64, "kg", description="ground-truth mass (null when unknown)"),
    Column("mass_source", _STR, description="unknown | simulation | scale"),
    Column("mu", _F64, "", description="ground-truth kinetic friction coefficient (null when unknown)"),
    Column("mu_source", _STR, description="unknown | simulation | incline | other"),
    Column("mu_incline_theta_deg", _F64, "deg", description="inclined-plane angle (mu_source incline)"),
    Column("mu_incline_distance_m", _F64, "m", description="inclined-plane sliding distance"),
    Column("mu_incline_times_s", pa.list_(_F64), "s", description="inclined-plane slide times"),
    Column("commanded_speed_mps", _F64, "m/s", nullable=False, description="|commanded EE velocity|"),
    Column("direction", pa.list_(_F64, 3), "", "world", nullable=False, description="unit push direction"),
    Column("seed", _I64, description="simulation seed"),
    Column("robot_profile", _STR, description="name of the robot profile the push was simulated with "
                                              "(null for real pushes and recordings made before profiles)"),
    Column("robot_profile_id", _STR, description="content id of that profile (RobotProfile.content_id; "
                                                 "info.json sources carry its values)"),
    Column("randomized", RANDOMIZED_TYPE, description="domain randomization: the values this push drew "
           "(name, value, unit; vectors as name[i], 0-based), then the sensor-noise model when noise was "
           "added; null for a push at its profile, a real push or an older recording"),
    Column("sample_rate_hz", _F64, "Hz", nullable=False, description="nominal sample rate"),
    Column("n_samples", _I32, "sample", nullable=False, description="samples in the per-sample table"),
    Column("status", _STR, nullable=False, description="ok | failed (as recorded)"),
    Column("failure_reason", _STR, nullable=False, description="recorded failure reason ('' if ok)"),
    Column("quality_flags", pa.list_(_STR), nullable=False, description="data-quality flags"),
    Column("contact_event_index", _I32, "sample", description="sample index of the recorded CONTACT event"),
    Column("contact_index", _I32, "sample", description="detected contact T_min (most negative EE acceleration)"),
    Column("window_start", _I32, "sample", description="first sample of the model window"),
    Column("window_length", _I32, "sample", nullable=False, description="model window length"),
    Column("smoothing", _STR, nullable=False, description="velocity smoothing applied to the window"),
    Column("valid", _BOOL, nullable=False, description="has a usable model window"),
    Column("invalid_reason", _STR, description="why not (null when valid)"),
    Column("domain", _STR, nullable=False, description="seen | ood_m | ood_mu | ood_m_mu | unknown"),
    Column("split", _STR, nullable=False, description="train | val | test"),
    Column("data_file", _STR, nullable=False, description="per-sample file holding this push"),
    Column("data_row_group", _I32, nullable=False, description="row group of this push in data_file"),
)


def arrow_schema(columns: tuple[Column, ...]) -> pa.Schema:
    return pa.schema([pa.field(c.name, c.dtype, nullable=c.nullable) for c in columns])


def describe_columns(columns: tuple[Column, ...]) -> dict[str, dict[str, Any]]:
    return {c.name: c.describe() for c in columns}


def chunk_path(table_dir: str, index: int, *, files_per_chunk: int = FILES_PER_CHUNK) -> str:
    """LeRobot-style name of the ``index``-th file of a table: ``<dir>/chunk-XXX/file-YYY.parquet``."""
    chunk, file = divmod(index, files_per_chunk)
    return f"{table_dir}/chunk-{chunk:03d}/file-{file:03d}.parquet"


# -- semantic versions ------------------------------------------------------------------------------
def parse_version(text: str, *, path: str | Path | None = None) -> tuple[int, int, int]:
    parts = str(text).strip().split(".")
    try:
        nums = [int(p) for p in parts]
    except ValueError:
        raise VersionError(f"format version {text!r} is not MAJOR.MINOR.PATCH", path=path) from None
    if not 1 <= len(nums) <= 3 or any(n < 0 for n in nums):
        raise VersionError(f"format version {text!r} is not MAJOR.MINOR.PATCH", path=path)
    nums += [0] * (3 - len(nums))
    return nums[0], nums[1], nums[2]


def check_compatible(found: str, *, wanted_major: str | int = FORMAT_VERSION.split(".")[0],
                     path: str | Path | None = None) -> tuple[int, int, int]:
    """Accept any version with the wanted MAJOR that this build can read; raise VersionError else."""
    try:  # the caller's request is checked first: a bad one is the caller's fault, not the file's
        want = parse_version(str(wanted_major))[0]
    except VersionError:
        raise InputError(f"requested format version {str(wanted_major)!r} is not a MAJOR version number "
                         f"such as {FORMAT_VERSION.split('.')[0]!r}") from None
    major, minor, patch = parse_version(found, path=path)
    ours = parse_version(FORMAT_VERSION)[0]
    if want != ours:
        raise VersionError(f"this build reads dataset format {ours}.x, not {want}.x",
                           path=path, hint="install a phypush version that reads it")
    if major != ours:
        raise VersionError(f"dataset format {found} is not readable by this build (reads {ours}.x)",
                           path=path, hint=MIGRATION_HINT)
    return major, minor, patch


# -- info.json --------------------------------------------------------------------------------------
MAX_INFO_BYTES = 64 * MIB


def read_info(root: str | Path) -> dict[str, Any]:
    path = Path(root) / INFO_PATH
    if not Path(root).is_dir():
        raise DatasetError("no such dataset folder", path=root)
    # refuses a symlinked meta/ or info.json: it could point at another dataset's description
    if optional_file(root, INFO_PATH, where=INFO_PATH) is None:
        raise DatasetError(f"not a PhyPush dataset: {INFO_PATH} is missing", path=root,
                           hint="create one with `phypush-data convert`")
    # a genuine info.json is tens of kB even for a large merged dataset
    text = read_text_capped(path, MAX_INFO_BYTES, what=INFO_PATH, error=DatasetError)
    try:
        info = json.loads(text)
    except json.JSONDecodeError as exc:
        raise DatasetError(f"malformed JSON ({exc})", path=path) from None
    if not isinstance(info, dict) or info.get("format") != FORMAT_NAME or "format_version" not in info:
        raise DatasetError(f"not a {FORMAT_NAME} info file (missing 'format'/'format_version')", path=path)
    check_info_shape(info, path)
    return info


# The types of the info.json fields the readers use (other fields are free). Checked on open, so a
# malformed file from another lab is one line here instead of a KeyError deep in a reader.
_INFO_TYPES: dict[str, type | tuple[type, ...]] = {
    "format_version": str, "name": str, "license": (str, type(None)), "creator": (str, type(None)),
    "citation": (str, type(None)), "episode_id_rule": str, "window": dict, "counts": dict,
    "sources": list, "masks": dict, "splits": dict, "tables": dict, "sample_rates_hz": list, "history": list}
_REQUIRED_INFO = ("format_version", "window", "tables")


def check_info_shape(info: dict[str, Any], path: Path) -> None:
    for key in _REQUIRED_INFO:
        if key not in info:
            raise DatasetError(f"info file has no {key!r}", path=path)
    for key, kind in _INFO_TYPES.items():
        if key in info and not isinstance(info[key], kind):
            raise DatasetError(f"info field {key!r} has the wrong type ({type(info[key]).__name__})", path=path)
    length, pre = info["window"].get("length"), info["window"].get("pre_contact", 0)
    for name, value, low in (("window.length", length, 1), ("window.pre_contact", pre, 0)):
        if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= 100_000:
            raise DatasetError(f"info field {name!r} must be a whole number in [{low}, 100000], got {value!r}",
                               path=path)
    for name in ("sources", "history"):
        if any(not isinstance(item, dict) for item in info.get(name, [])):
            raise DatasetError(f"info field {name!r} must be a list of objects", path=path)
    for name in ("masks", "splits", "tables", "counts"):
        if any(not isinstance(v, (dict, list, str, int, float, type(None))) for v in info.get(name, {}).values()):
            raise DatasetError(f"info field {name!r} holds a value of an unknown kind", path=path)


def dumps_json(obj: Any) -> str:
    """Deterministic JSON (sorted keys, fixed float formatting) so reruns give identical bytes."""
    return json.dumps(obj, indent=2, sort_keys=True, ensure_ascii=False, allow_nan=False) + "\n"


def write_text(path: str | Path, text: str) -> None:
    """Write a file via a temp file + os.replace (a reader never sees half a file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
