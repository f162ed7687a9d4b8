"""MCAP logs: channels and schemas, the recorder, readers and analysis."""

from logs.reader import read_messages, read_recorded
from logs.recorder import McapRecorder

__all__ = ["McapRecorder", "read_messages", "read_recorded"]
