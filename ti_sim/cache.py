"""On-disk cache of named numpy arrays: results keyed by a SHA-256 of their inputs,
stored as one .npz file each and written atomically (written_atomically, which the program's
other outputs use too) so a crash never leaves a torn file; an unreadable file is computed
again with one warning."""
from __future__ import annotations

import contextlib
import glob
import hashlib
import os
import sys
from typing import Callable

import numpy as np


CACHE_DIR = os.environ.get("TI_DESTRUCTION_CACHE",
                           os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), ".cache"))
"""Where precomputed packings, settled states and tables are kept, keyed by their inputs."""


def _source_digest(folder: str) -> str:
    hasher = hashlib.sha256()
    for path in sorted(glob.glob(os.path.join(folder, "*.py"))):
        with open(path, "rb") as handle:
            hasher.update(handle.read())
    return hasher.hexdigest()


SOLVER_SOURCE = _source_digest(os.path.dirname(os.path.abspath(__file__)))
"""SHA-256 of the solver's source files (ti_sim/*.py), part of the key of the settled states and
the spectral stable steps: one cached by another tree of the code, whose bits may differ, is
not reused, though its inputs alone would say it is the same. (Packings and contact tables,
slower to build and plain numpy, carry version numbers instead.)"""


def _feed(hasher, part) -> None:
    # Every part is tagged with its type so that e.g. b"1" and 1 and "1" hash differently.
    if isinstance(part, (bytes, bytearray, memoryview)):
        data = bytes(part)
        hasher.update(b"b%d:" % len(data))
        hasher.update(data)
    elif isinstance(part, np.ndarray):
        array = np.ascontiguousarray(part)
        header = f"a{array.dtype.str}{array.shape}:".encode()
        hasher.update(header)
        hasher.update(array.tobytes())
    elif isinstance(part, str):
        data = part.encode("utf-8")
        hasher.update(b"s%d:" % len(data))
        hasher.update(data)
    elif isinstance(part, (bool, np.bool_)):
        hasher.update(b"t1:" if part else b"t0:")
    elif isinstance(part, (int, np.integer)):
        hasher.update(b"i" + str(int(part)).encode() + b":")
    elif isinstance(part, (float, np.floating)):
        # repr of a Python float round-trips exactly, so it is a stable key.
        hasher.update(b"f" + repr(float(part)).encode() + b":")
    elif part is None:
        hasher.update(b"n:")
    elif isinstance(part, (tuple, list)):
        hasher.update(b"(%d:" % len(part))
        for item in part:
            _feed(hasher, item)
        hasher.update(b")")
    else:
        raise TypeError(f"cannot use a {type(part).__name__} as a cache key part")


def cache_key(key_parts: tuple) -> str:
    """Hex SHA-256 of the key parts (bytes, str, numbers, arrays, nested tuples)."""
    hasher = hashlib.sha256()
    _feed(hasher, tuple(key_parts))
    return hasher.hexdigest()


def cached(cache_dir: str | None, key_parts: tuple,
           build: Callable[[], dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Return the arrays stored under `key_parts` in `cache_dir`, building and saving them
    first when absent. With cache_dir=None this is just build()."""
    if cache_dir is None:
        return build()
    os.makedirs(cache_dir, exist_ok=True)
    path = os.path.join(cache_dir, cache_key(key_parts) + ".npz")
    if os.path.exists(path):
        try:
            with np.load(path, allow_pickle=False) as stored:
                return {name: stored[name] for name in stored.files}
        except Exception as err:  # a torn or foreign file: zipfile, numpy and OS errors alike
            print(f"warning: the cache file {path} is unreadable ({type(err).__name__}); "
                  "computing it again.", file=sys.stderr, flush=True)
    arrays = build()
    with written_atomically(path) as temp_path:
        with open(temp_path, "wb") as handle:
            np.savez(handle, **arrays)
    return arrays


@contextlib.contextmanager
def written_atomically(path: str):
    """Yields a temporary path beside `path` (same extension, so writers that go by it still
    work, and the process id, so that two processes never share one); renamed to `path` when
    the block ends normally, removed when it fails. A process killed while writing leaves no
    torn file under `path`; the temporaries of killed earlier runs for it are removed first."""
    folder, name = os.path.split(os.path.abspath(path))
    stem, ext = os.path.splitext(name)
    for stale in glob.glob(os.path.join(folder, glob.escape(f".{stem}.partial-") + "*" + glob.escape(ext))):
        pid = stale[len(os.path.join(folder, f".{stem}.partial-")):-len(ext) or None]
        if pid.isdigit() and not _running(int(pid)):
            with contextlib.suppress(OSError):
                os.unlink(stale)
    temp_path = os.path.join(folder, f".{stem}.partial-{os.getpid()}{ext}")
    try:
        yield temp_path
        os.replace(temp_path, path)
    except BaseException:
        if os.path.exists(temp_path):
            os.unlink(temp_path)
        raise


def _running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
