"""What a PhyPush push looks like as a LeRobot v3 episode: the features and the fixed layout.

Target: LeRobot 0.6.1, dataset ``codebase_version`` "v3.0" (``lerobot/datasets/utils.py``,
``feature_utils.py``, ``dataset_metadata.py`` at tag v0.6.1). Layout::

    meta/info.json                              codebase_version, fps, features (dtype, shape, names)
    meta/stats.json                             per feature: min max mean std count q01 q10 q50 q90 q99
    meta/tasks.parquet                          task (pandas index) → task_index
    meta/episodes/chunk-000/file-000.parquet    one row per episode: tasks, length, file and frame
                                                ranges, stats/<feature>/<stat>, PhyPush labels
    data/chunk-000/file-000.parquet             one row per frame, one row group per episode
    meta/phypush.json                           (ours) source dataset, licence, units, signal map

LeRobot keeps one integer fps and no units; the units live in ``meta/phypush.json`` and in the
feature names (``v_ee_mps``), which follow PhyPush's unit-suffix rule.
"""
from __future__ import annotations

from dataclasses import dataclass

CODEBASE_VERSION = "v3.0"
LEROBOT_VERSION = "0.6.1"  # the LeRobot release whose v3.0 layout this follows
CHUNKS_SIZE = 1000  # files per chunk folder (LeRobot DEFAULT_CHUNK_SIZE)
DATA_FILES_SIZE_IN_MB = 100  # LeRobot DEFAULT_DATA_FILE_SIZE_IN_MB
VIDEO_FILES_SIZE_IN_MB = 200  # LeRobot DEFAULT_VIDEO_FILE_SIZE_IN_MB (no videos here)
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
TASKS_PATH = "meta/tasks.parquet"
PHYPUSH_PATH = "meta/phypush.json"
CARD_PATH = "README.md"
EXPORT_FORMAT = "phypush-lerobot-export"
EXPORT_VERSION = 1
SPLIT_ORDER = ("train", "val", "test")  # episodes are written split by split: LeRobot's "start:end" ranges


@dataclass(frozen=True)
class Signal:
    """One per-frame LeRobot feature built from PhyPush sample (or episode) columns."""

    key: str  # LeRobot feature name
    columns: tuple[str, ...]  # PhyPush columns, one per dimension (also the feature's ``names``)
    unit: str
    description: str
    per_episode: bool = False  # a label repeated on every frame of the push
    sim_only: bool = False  # present only when every exported frame has it


PUSH_AXIS = "along the push direction (world frame)"
SIGNALS: tuple[Signal, ...] = (
    Signal("observation.state", ("v_ee_mps", "v_ee_cmd_mps"), "m/s",
           f"measured end-effector velocity and its command, {PUSH_AXIS}"),
    Signal("action", ("v_ee_cmd_mps",), "m/s", f"commanded end-effector velocity, {PUSH_AXIS}"),
    Signal("observation.x_ee_m", ("x_ee_m",), "m", f"end-effector displacement since the first frame, {PUSH_AXIS}"),
    Signal("mass_kg", ("mass_kg",), "kg", "ground-truth object mass (constant per episode; NaN when unknown)",
           per_episode=True),
    Signal("mu", ("mu",), "", "ground-truth kinetic friction coefficient (constant per episode; NaN when unknown)",
           per_episode=True),
    Signal("sim.v_obj_mps", ("v_obj_mps",), "m/s", f"object CoM velocity, {PUSH_AXIS} (simulation only)",
           sim_only=True),
    Signal("sim.a_obj_mps2", ("a_obj_mps2",), "m/s^2", f"object CoM acceleration, {PUSH_AXIS} (simulation only)",
           sim_only=True),
    Signal("sim.f_push_n", ("f_push_n",), "N", f"pusher force on the object, {PUSH_AXIS} (simulation only)",
           sim_only=True),
    Signal("sim.f_fric_n", ("f_fric_n",), "N", "magnitude of the tangential table force (simulation only)",
           sim_only=True),
    Signal("sim.f_norm_n", ("f_norm_n",), "N", "table normal force magnitude (simulation only)", sim_only=True),
    Signal("sim.f_net_n", ("f_net_n",), "N", f"net force on the object = m·a, {PUSH_AXIS} (simulation only)",
           sim_only=True),
)
# LeRobot's DEFAULT_FEATURES (lerobot/utils/constants.py), in its order and dtypes
DEFAULT_FEATURES = {
    "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}
# PhyPush episode columns that describe PhyPush's own file layout, meaningless in an export
LAYOUT_COLUMNS = ("data_file", "data_row_group")
# LeRobot's own episode-table columns (a PhyPush column of the same name would clash)
LEROBOT_EPISODE_COLUMNS = ("episode_index", "tasks", "length", "data/chunk_index", "data/file_index",
                           "dataset_from_index", "dataset_to_index", "meta/episodes/chunk_index",
                           "meta/episodes/file_index")


def feature_of(signal: Signal) -> dict:
    return {"dtype": "float32", "shape": [len(signal.columns)], "names": list(signal.columns)}


def chunk_file(index: int) -> tuple[int, int]:
    """(chunk_index, file_index) of the ``index``-th file (LeRobot's update_chunk_file_indices)."""
    return divmod(index, CHUNKS_SIZE)
