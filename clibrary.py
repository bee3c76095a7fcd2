"""C sources compiled once per machine and loaded through ``ctypes``.

A source is compiled with the C compiler (``$CC``, else ``cc``) into a cache
directory (``$VHOP_CACHE_DIR``, else ``$XDG_CACHE_HOME/vhop-htf`` or
``~/.cache/vhop-htf``), under a name keyed by the source, the compiler and
its flags. Where it cannot be built, :func:`load` warns once with the
compiler's reason and returns None: every caller keeps a Python path.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import subprocess
import tempfile
import warnings
from pathlib import Path

FLAGS = ("-O2", "-shared", "-fPIC")

_LOADED: dict = {}


def cache_dir() -> Path:
    """Where the compiled libraries are kept."""
    if os.environ.get("VHOP_CACHE_DIR"):
        return Path(os.environ["VHOP_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "vhop-htf"


def _compile(source: Path, target: Path, cc: str) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=target.parent)
    os.close(fd)
    try:
        subprocess.run([cc, *FLAGS, "-o", tmp, str(source), "-lm"], check=True,
                       capture_output=True, text=True)
        os.replace(tmp, target)  # atomic: parallel test workers may compile at once
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def load(source: Path, what: str, fallback: str):
    """The library compiled from the C file ``source`` (a ``ctypes.CDLL``), or None where
    it cannot be built; then one RuntimeWarning says that ``what`` could not be built, the
    compiler's reason, and ``fallback`` (what is used instead)."""
    source = Path(source)
    if source in _LOADED:
        return _LOADED[source]
    cc = os.environ.get("CC", "cc")
    key = hashlib.sha256(source.read_bytes() + " ".join((cc,) + FLAGS).encode()).hexdigest()[:16]
    lib = None
    try:
        target = cache_dir() / f"{source.stem}-{key}.so"
        if not target.exists():
            try:
                _compile(source, target, cc)
            except PermissionError:
                target = Path(tempfile.gettempdir()) / "vhop-htf" / target.name
                if not target.exists():
                    _compile(source, target, cc)
        lib = ctypes.CDLL(str(target))
    except (OSError, subprocess.CalledProcessError) as err:
        detail = getattr(err, "stderr", "") or str(err)
        warnings.warn(f"{what} could not be built with {cc!r} ({detail.strip()[:200]}); "
                      f"{fallback}", RuntimeWarning, stacklevel=3)
    _LOADED[source] = lib
    return lib
