"""The recording format (docs/recordings.md): one package owns reading, validating and writing it.

A session is a folder holding `session.toml`, one MJPEG AVI per camera, one timestamp file per
camera (one capture time per line, seconds), optional background images and, usually, the scene
file. `SessionWriter` checkpoints so that an interrupted recording is still a valid session;
`load_session` validates everything a replay relies on and raises a one-line `SessionError`.

Modules: `model` (the records, `KINDS`, `SessionError`), `reader` (`load_session`, `iter_frames`),
`writer` (`SessionWriter`, `ground_truth_to_toml`), `repair` (`repair_session`: commit the frames
a killed recording wrote after its last checkpoint); the check command is recordings.commands.session
(`python -m recordings.session DIR`).
"""

from recordings.session.model import (FORMAT_VERSION, KINDS, SESSION_FILE, STATUSES, CameraRecording, GroundTruth,
                                      Person, Session, SessionError)
from recordings.session.reader import iter_frames, load_session, read_background
from recordings.session.repair import CameraRepair, RepairReport, repair_session
from recordings.session.writer import SessionWriter, ground_truth_to_toml

__all__ = [
    "CameraRepair", "RepairReport", "repair_session",
    "FORMAT_VERSION", "KINDS", "SESSION_FILE", "STATUSES", "CameraRecording", "GroundTruth", "Person", "Session",
    "SessionError", "SessionWriter", "ground_truth_to_toml", "iter_frames", "load_session", "read_background",
]
