"""On-disk cache of preprocessed data and the atomic writes behind it.

Every file the data package writes (cached windows, cached scene maps, split files) goes through
:func:`atomic_write`, so an interrupted run never leaves a half-written file under the final name.
Cache entries are named by :func:`cache_key`, a hash of the source files' identity (resolved path,
size, modification time) and of the settings that shaped the result, plus a format version.
"""

from __future__ import annotations

import glob
import hashlib
import json
import os
import tempfile
import zipfile
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import IO

import numpy as np

from peft_motion.output import warn


CACHE_FORMAT_VERSION = 1
CACHE_ENV_VAR = "PEFT_MOTION_CACHE"


def default_cache_dir() -> Path:
    """`$PEFT_MOTION_CACHE` if set, else `~/.cache/peft_motion`."""
    env = os.environ.get(CACHE_ENV_VAR)
    return Path(env) if env else Path.home() / ".cache" / "peft_motion"


def resolve_cache_dir(cache_dir: str | os.PathLike | None) -> Path | None:
    """`"auto"` → :func:`default_cache_dir`, `None` → caching off, anything else → that folder."""
    if cache_dir is None:
        return None
    if isinstance(cache_dir, str) and cache_dir == "auto":
        return default_cache_dir()
    return Path(cache_dir)


def file_identity(path: str | os.PathLike) -> dict:
    """What identifies a source file's content for the cache: resolved path, size and mtime (ns)."""
    path = Path(path).resolve()
    stat = path.stat()
    return {"path": str(path), "size": stat.st_size, "mtime_ns": stat.st_mtime_ns}


def cache_key(sources: Iterable[str | os.PathLike], **settings) -> str:
    """Hex digest over the sources' identities, the settings and the cache format version."""
    payload = {
        "version": CACHE_FORMAT_VERSION,
        "sources": [file_identity(p) for p in sources],
        "settings": settings,
    }
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()[:20]


def atomic_write(path: str | os.PathLike, write: Callable[[IO[bytes]], None]) -> Path:
    """Call `write(file)` on a temporary file beside `path`, then move it into place with `os.replace`.

    The file gets the permissions the umask gives any new file (``mkstemp`` alone would make it 0600). On any
    error the temporary file is removed and `path` is left as it was. The temporary's name carries the writer's
    pid; after a write, temporaries of `path` left by writers no longer alive (a killed run) are removed.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp_name, path)
    except BaseException:
        Path(tmp_name).unlink(missing_ok=True)
        raise
    _remove_orphaned_temporaries(path)
    return path


def _umask() -> int:
    """The process's umask: read from ``/proc`` where there is one (setting it to read it races other threads)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except OSError:
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _remove_orphaned_temporaries(path: Path) -> None:
    for temporary in path.parent.glob(f".{glob.escape(path.name)}.*.tmp"):
        pid = temporary.name[len(path.name) + 2 :].split(".", 1)[0]
        if pid.isdigit() and not _process_alive(int(pid)):
            temporary.unlink(missing_ok=True)


def _process_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, someone else's
        return True
    return True


def save_npz(path: str | os.PathLike, arrays: Mapping[str, np.ndarray]) -> Path:
    """Atomically write a compressed `.npz` of `arrays`."""
    return atomic_write(path, lambda handle: np.savez_compressed(handle, **arrays))


def save_json(path: str | os.PathLike, obj) -> Path:
    """Atomically write `obj` as indented JSON."""
    text = json.dumps(obj, indent=2, sort_keys=False) + "\n"
    return atomic_write(path, lambda handle: handle.write(text.encode()))


def load_npz(path: str | os.PathLike) -> dict[str, np.ndarray] | None:
    """Arrays of a cached `.npz`, or `None` when it is absent or unreadable (a warning says which)."""
    path = Path(path)
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            return {name: data[name] for name in data.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as error:  # corrupt entry = a miss
        warn(f"Ignoring unreadable cache file {path} ({error}); it will be rebuilt.")
        return None


def cached_arrays(
    cache: Path | None, entry_name: str, sources, settings: dict, build: Callable[[], dict[str, np.ndarray]]
) -> dict[str, np.ndarray]:
    """``build()``'s arrays, read from ``cache / f"{entry_name}-{key}.npz"`` when present, else built and saved.

    ``entry_name`` may hold a sub-folder (``"sdd/deathCircle_2"``). The key covers the ``sources`` files (path,
    size, mtime) and ``settings``; ``cache=None`` always builds.
    """
    if cache is None:
        return build()
    entry = cache / f"{entry_name}-{cache_key(sources, **settings)}.npz"
    arrays = load_npz(entry)
    if arrays is None:
        arrays = build()
        save_npz(entry, arrays)
    return arrays
