"""PhyPush data toolkit: recordings (MCAP), datasets (Parquet), simulation, real-robot logging.

Importing this package loads neither torch, MuJoCo nor Rerun; those load in the modules that use them.
"""
from phypush_data.errors import (ChecksumError, DatasetError, EmptyPushError, ForeignSchemaError, InputError,
                                 NotMcapError, PhyPushError, RecordingError, VersionError)
from phypush_data.dataset import Dataset, describe, merge, open_dataset
from phypush_data.recording import Recorder, Recording, iter_pushes, read_recording
from phypush_data.version import __version__

__all__ = [
    "ChecksumError", "Dataset", "DatasetError", "EmptyPushError", "ForeignSchemaError", "InputError", "NotMcapError",
    "PhyPushError", "Recorder", "RecordingError", "Recording", "VersionError", "__version__", "iter_pushes",
    "read_recording", "describe", "merge", "open_dataset",
]
