"""One way to replace a file: written aside, flushed to the disk, then moved over the old one in
one rename, so that a kill, a power cut or a full disk leaves the old file or the new, never a
torn one. Every results file the project writes goes through here."""

from __future__ import annotations

import json
import os
from pathlib import Path

__all__ = ["atomic_write", "atomic_json", "aside"]


def aside(path: str | Path) -> Path:
    """Where `path`'s next version is written before it replaces it: `.NAME.tmp` beside it."""
    path = Path(path)
    return path.with_name("." + path.name + ".tmp")


def atomic_write(path: str | Path, data: str | bytes) -> None:
    """Replace `path` with `data` (text or bytes) atomically; on an OSError (a full or read-only
    disk) the old file stays, nothing is left aside, and the error goes to the caller."""
    path = Path(path)
    tmp = aside(path)
    try:
        binary = isinstance(data, bytes)
        with open(tmp, "wb" if binary else "w", **({} if binary else {"newline": ""})) as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError:
        tmp.unlink(missing_ok=True)
        raise


def atomic_json(path: str | Path, data, **dumps) -> None:
    """Replace `path` with `data` as JSON (json.dumps's keywords), atomically."""
    atomic_write(path, json.dumps(data, **dumps))
