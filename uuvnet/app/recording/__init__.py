"""Rerun recordings of runs: the writer (an observer), the reader, and their shared style."""

from uuvnet.app.recording.reader import Recording, check_rrd, load_rrd, read_entities
from uuvnet.app.recording.style import uuv_palette
from uuvnet.app.recording.writer import RerunRecorder, make_blueprint

__all__ = [
    "Recording",
    "RerunRecorder",
    "check_rrd",
    "load_rrd",
    "make_blueprint",
    "read_entities",
    "uuv_palette",
]
