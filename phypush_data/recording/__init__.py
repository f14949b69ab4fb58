"""Writing and reading PhyPush MCAP recordings."""
from phypush_data.recording.reader import Integrity, Recording, iter_pushes, read_recording
from phypush_data.recording.writer import PushWriter, Recorder

__all__ = ["Integrity", "PushWriter", "Recorder", "Recording", "iter_pushes", "read_recording"]
