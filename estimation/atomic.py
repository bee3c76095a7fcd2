"""Files written whole or not at all: a temporary file beside the target, then a rename."""
from __future__ import annotations

import os
from pathlib import Path
from typing import BinaryIO, Callable


def atomic_write(path, write: Callable[[BinaryIO], None]) -> Path:
    """Call ``write(fh)`` on a temporary file beside ``path``, then rename it to ``path``.

    An interrupted write leaves the old file (or none), never a partial one;
    the rename is atomic on one file system (``os.replace``).
    """
    path = Path(path)
    if not path.parent.is_dir():
        from .errors import FileError
        raise FileError(path, f"cannot be written: the directory {path.parent} does not exist")
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "wb") as fh:
            write(fh)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path
