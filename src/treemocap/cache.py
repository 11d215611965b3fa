"""Cache files: versioned ``.npz`` archives with a JSON header and checksum, written atomically.

Every cached artifact (pose database, pose trees) is one ``.npz`` holding its arrays plus a
``__meta__`` entry: a JSON object with the format ``version``, a ``key`` that names what it
was built from (data and code fingerprints) and a SHA-256 ``checksum`` of the arrays. Loading
never unpickles (``allow_pickle=False``).
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path

import numpy as np
import platformdirs

ENV_CACHE = "TREEMOCAP_CACHE"
ENV_DATA = "TREEMOCAP_DATA"


class CacheError(ValueError):
    """A cache file that is missing, corrupt, stale or of another version."""


def cache_dir() -> Path:
    """``$TREEMOCAP_CACHE`` or the user cache dir, created if needed."""
    d = Path(os.environ.get(ENV_CACHE) or platformdirs.user_cache_dir("treemocap"))
    d.mkdir(parents=True, exist_ok=True)
    return d


def mocap_dir(explicit: str | Path | None = None) -> Path:
    """Where the mocap BVH files are: ``explicit``, else ``$TREEMOCAP_DATA``, else
    ``../shared/data/mocap`` beside the checkout (or the working directory), else
    ``<cache>/mocap``.

    Raises
    ------
    ValueError
        If the chosen folder does not exist, naming it.
    """
    if explicit is not None:
        p = Path(explicit)
        if not p.is_dir():
            raise ValueError(f"{p}: mocap folder not found")
        return p
    env = os.environ.get(ENV_DATA)
    if env:
        p = Path(env)
        if not p.is_dir():
            raise ValueError(f"{p}: mocap folder (from ${ENV_DATA}) not found")
        return p
    here = Path(__file__).resolve()
    candidates = [here.parents[2].parent / "shared" / "data" / "mocap",
                  Path.cwd().parent / "shared" / "data" / "mocap"]
    for c in candidates:
        if c.is_dir():
            return c
    p = cache_dir() / "mocap"
    if p.is_dir():
        return p
    raise ValueError("no mocap data found: pass --mocap DIR or set $TREEMOCAP_DATA "
                     f"(looked in {', '.join(str(c) for c in candidates)} and {p})")


def fingerprint(*parts: object) -> str:
    """A short stable hash of JSON-serialisable parts."""
    h = hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode())
    return h.hexdigest()[:16]


def files_fingerprint(paths: list[Path]) -> str:
    """Fingerprint of files by name, size and modification time."""
    return fingerprint([(p.name, p.stat().st_size, int(p.stat().st_mtime)) for p in sorted(paths)])


def _checksum(arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for k in sorted(arrays):
        a = np.ascontiguousarray(arrays[k])
        h.update(k.encode())
        h.update(str(a.dtype).encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def save_npz(path: str | Path, arrays: dict[str, np.ndarray], *, version: int, key: str,
             info: dict | None = None, compress: bool = True) -> None:
    """Write arrays and a metadata header atomically (temp file, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    meta = {"version": version, "key": key, "checksum": _checksum(arrays), "info": info or {}}
    payload = dict(arrays)
    payload["__meta__"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            (np.savez_compressed if compress else np.savez)(f, **payload)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def load_npz(path: str | Path, *, version: int | None = None, key: str | None = None
             ) -> tuple[dict[str, np.ndarray], dict]:
    """Load and verify a file written by :func:`save_npz`.

    Raises
    ------
    CacheError
        Missing, unreadable, corrupt (checksum), other version or other key; the message
        names the file and the reason.
    """
    path = Path(path)
    if not path.is_file():
        raise CacheError(f"{path}: not found")
    try:
        with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as e:  # zip, zlib and format errors all mean "corrupt"
        raise CacheError(f"{path}: unreadable or corrupt ({type(e).__name__}: {e})") from None
    raw = arrays.pop("__meta__", None)
    if raw is None:
        raise CacheError(f"{path}: no metadata header")
    try:
        meta = json.loads(raw.tobytes().decode())
    except (UnicodeDecodeError, json.JSONDecodeError):
        raise CacheError(f"{path}: corrupt metadata header") from None
    if version is not None and meta.get("version") != version:
        raise CacheError(f"{path}: format version {meta.get('version')}, expected {version}")
    if key is not None and meta.get("key") != key:
        raise CacheError(f"{path}: stale (built from other data or code)")
    if meta.get("checksum") != _checksum(arrays):
        raise CacheError(f"{path}: checksum mismatch (corrupt)")
    return arrays, meta
