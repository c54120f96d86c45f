"""Checkpoints: whole training states as msgpack, written atomically.

``save`` writes to a temporary file in the same folder, flushes and fsyncs it, then renames it
over the target, so a crash leaves either the old checkpoint or the new one, never half of one.
``load`` restores into a template of the same structure (a freshly initialised state).
"""

from __future__ import annotations

import os
import pathlib
import tempfile
from typing import Any

from flax import serialization


def save(path: str | os.PathLike, state: Any) -> None:
    path = pathlib.Path(path)
    data = serialization.to_bytes(state)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def load(path: str | os.PathLike, template: Any) -> Any:
    with open(path, "rb") as f:
        return serialization.from_bytes(template, f.read())
