"""Writing and reading PhyPush MCAP recordings."""
from phypush_data.recording.files import find_recordings
from phypush_data.recording.limits import ReadLimits
from phypush_data.recording.reader import Integrity, Recording, iter_pushes, read_recording, read_session
from phypush_data.recording.writer import PushWriter, Recorder

__all__ = ["Integrity", "PushWriter", "ReadLimits", "Recorder", "Recording", "find_recordings", "iter_pushes",
           "read_recording", "read_session"]
