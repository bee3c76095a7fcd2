"""C sources compiled once per machine and loaded through ``ctypes``.

A source is compiled with the C compiler (``$CC``, else ``cc``) into a cache
directory (``$VHOP_CACHE_DIR``, else ``$XDG_CACHE_HOME/vhop-htf`` or
``~/.cache/vhop-htf``), under a name keyed by everything that makes the library:
the source, the compiler's path and its ``--version`` text, the flags, the
platform and the machine's architecture. A cache directory this user does not own,
or that others may write to, is not used (another user could plant a library in
it): the library is then built in a private temporary directory of this process.
Where it cannot be built, :func:`load` warns once with the compiler's reason and
returns None: every caller keeps a Python path.
"""
from __future__ import annotations

import atexit
import ctypes
import hashlib
import os
import platform
import shutil
import stat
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


def private_dir(path: Path) -> bool:
    """Whether ``path`` is a directory of this user's that no one else may write to."""
    try:
        st = path.stat()
    except OSError:
        return False
    owner_ok = not hasattr(os, "getuid") or st.st_uid == os.getuid()
    return stat.S_ISDIR(st.st_mode) and owner_ok and not st.st_mode & (stat.S_IWGRP | stat.S_IWOTH)


def compiler_identity(cc: str) -> str:
    """The compiler's resolved path and ``--version`` text (raises OSError where there is
    no such compiler)."""
    exe = shutil.which(cc)
    if exe is None:
        raise FileNotFoundError(f"no compiler {cc!r} on PATH")
    out = subprocess.run([exe, "--version"], capture_output=True, text=True, timeout=60)
    return f"{os.path.realpath(exe)}\n{out.stdout}{out.stderr}"


def library_key(source: bytes, cc_identity: str) -> str:
    """The cache name's key: the source, the compiler, the flags and the platform."""
    parts = [source, cc_identity.encode(), " ".join(FLAGS).encode(),
             f"{platform.system()} {platform.machine()} {ctypes.sizeof(ctypes.c_void_p)}".encode()]
    return hashlib.sha256(b"\0".join(parts)).hexdigest()[:20]


def _compile(source: Path, target: Path, cc: str) -> None:
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=target.parent)
    os.close(fd)
    try:
        subprocess.run([cc, *FLAGS, "-o", tmp, str(source), "-lm"], check=True,
                       capture_output=True, text=True)
        os.replace(tmp, target)  # atomic: parallel test workers may compile at once
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


_SCRATCH: list = []


def scratch_dir() -> Path:
    """This process's private directory (mode 0700), removed at exit."""
    if not _SCRATCH:
        _SCRATCH.append(Path(tempfile.mkdtemp(prefix="vhop-htf-")))
        atexit.register(shutil.rmtree, _SCRATCH[0], True)
    return _SCRATCH[0]


def library_dir() -> Path:
    """The cache directory, made private where it is new; this process's scratch
    directory where the cache cannot be made or is not private."""
    path = cache_dir()
    try:
        path.mkdir(mode=0o700, parents=True, exist_ok=True)
    except OSError:
        return scratch_dir()
    return path if private_dir(path) else scratch_dir()


def load(source: Path, what: str, fallback: str):
    """The library compiled from the C file ``source`` (a ``ctypes.CDLL``), or None where
    it cannot be built; then one RuntimeWarning says that ``what`` could not be built, the
    compiler's reason, and ``fallback`` (what is used instead)."""
    source = Path(source)
    if source in _LOADED:
        return _LOADED[source]
    cc = os.environ.get("CC", "cc")
    lib = None
    try:
        key = library_key(source.read_bytes(), compiler_identity(cc))
        target = library_dir() / f"{source.stem}-{key}.so"
        if not target.exists():
            try:
                _compile(source, target, cc)
            except PermissionError:  # a cache we may read but not write
                target = scratch_dir() / target.name
                _compile(source, target, cc)
        lib = ctypes.CDLL(str(target))
    except (OSError, subprocess.SubprocessError) as err:
        detail = getattr(err, "stderr", "") or str(err)
        warnings.warn(f"{what} could not be built with {cc!r} ({detail.strip()[:200]}); "
                      f"{fallback}", RuntimeWarning, stacklevel=3)
    _LOADED[source] = lib
    return lib


def compiler_required() -> bool:
    """Whether a missing compiled library is an error (``VHOP_REQUIRE_C=1``: CI, where a
    compiler is installed) rather than a reason to skip its tests."""
    return os.environ.get("VHOP_REQUIRE_C") == "1"
