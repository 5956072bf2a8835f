"""One way to write a Rerun recording (``.rrd``) file: deterministic and atomic.

:func:`recording` opens an ``rr.RecordingStream`` whose recording id is the uuid5 of a name
(the same inputs give the same id, so a viewer treats a re-run as the same recording), with no
wall-clock log time, no log tick and no recording properties (nothing in the file depends on
when it was written), saves it to a temporary file next to the target and renames it into
place when the ``with`` block ends without an error (:func:`cobot_calib.io.files.atomic_path`).
"""
from __future__ import annotations

import contextlib
import uuid
from pathlib import Path

from cobot_calib.io.files import atomic_path


def recording_id(name: str) -> uuid.UUID:
    """The deterministic recording id of ``name``: ``uuid5(NAMESPACE_URL, name)``."""
    return uuid.uuid5(uuid.NAMESPACE_URL, name)


@contextlib.contextmanager
def recording(path: str | Path, application_id: str, name: str, blueprint=None):
    """``with recording(path, app, name) as rec: rec.log(...)``: a recording saved to ``path``.

    ``application_id``: Rerun's application id (groups recordings in the viewer); ``name``:
    what identifies this recording (e.g. the hash of its inputs), mapped to the recording id by
    :func:`recording_id`; ``blueprint``: the default blueprint stored in the file, or None.
    On an error inside the block no file is left behind.
    """
    import rerun as rr

    # no time-based batching: chunks are cut only by the final flush, so two writes of the same
    # data give the same chunks (the SDK's row ids are then the only difference)
    rec = rr.RecordingStream(application_id, recording_id=recording_id(name), send_properties=False,
                             batcher_config=rr.ChunkBatcherConfig.NEVER())
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    with atomic_path(path) as tmp:
        try:
            rec.save(tmp, default_blueprint=blueprint)
            yield rec
            rec.flush()
        finally:
            rec.disconnect()
