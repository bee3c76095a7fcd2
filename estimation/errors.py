"""The project's own errors: what it refuses, named where the bad input enters.

Both are ``ValueError`` subclasses, so a caller that catches ``ValueError``
catches them; the ``vhop`` command prints their message and exits with 2.
"""
from __future__ import annotations

from pathlib import Path


class VhopError(ValueError):
    """Input the project refuses; the message names the value and what is allowed."""


class FileError(VhopError):
    """A file that cannot be read as what it must be, or a path that cannot be written.

    The message starts with the file's path and names the field at fault where one is
    (``path``, ``field`` and ``reason`` are kept as attributes).
    """

    def __init__(self, path, reason: str, field: str | None = None):
        self.path, self.field, self.reason = Path(path), field, reason
        super().__init__(f"{path}: " + (f"field {field!r}: " if field else "") + reason)
