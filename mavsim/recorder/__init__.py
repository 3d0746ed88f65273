"""Episode recordings: stream a run to a Rerun ``.rrd`` and read it back (docs/RECORDING.md)."""

from mavsim.recorder.reader import MetricSummary, RecordingSummary, read_recording
from mavsim.recorder.recorder import Recorder, default_blueprint
from mavsim.recorder.records import CameraRecord, MessageRecord, StepRecord
from mavsim.recorder.rrd_tools import merge_recordings, rerun_executable, verify_rrd

__all__ = [
    "CameraRecord",
    "MessageRecord",
    "MetricSummary",
    "Recorder",
    "RecordingSummary",
    "StepRecord",
    "default_blueprint",
    "merge_recordings",
    "read_recording",
    "rerun_executable",
    "verify_rrd",
]
