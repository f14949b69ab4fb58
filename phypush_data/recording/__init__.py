"""Writing and reading PhyPush MCAP recordings."""
from phypush_data.recording.limits import ReadLimits
from phypush_data.recording.reader import Integrity, Recording, iter_pushes, read_recording, read_session
from phypush_data.recording.writer import PushWriter, Recorder

__all__ = ["Integrity", "PushWriter", "ReadLimits", "Recorder", "Recording", "iter_pushes", "read_recording",
           "read_session"]
