"""The per-user cache folder: the built native library and reference-model designs.

``$AUV_SIM_CACHE`` if set, else ``$XDG_CACHE_HOME/auv-sim``, else ``~/.cache/auv-sim``. Everything in it
can be deleted at any time; it is rebuilt on demand."""

from __future__ import annotations

import os
from pathlib import Path


def cache_dir() -> Path:
    if os.environ.get("AUV_SIM_CACHE"):
        return Path(os.environ["AUV_SIM_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "auv-sim"


def memo_json(namespace: str, key: str, compute, *, version: bytes = b""):
    """``compute()``'s JSON-able result, kept in ``cache_dir()/namespace/`` under a digest of ``key``
    and ``version`` (for example the source of the code that computes it)."""
    import hashlib
    import json

    from .atomic import write_text

    digest = hashlib.sha256(key.encode() + b"\0" + version).hexdigest()[:24]
    path = cache_dir() / namespace / f"{digest}.json"
    try:
        return json.loads(path.read_text(encoding="utf-8"))["value"]
    except (OSError, ValueError, KeyError):
        pass
    value = compute()
    try:
        write_text(path, json.dumps({"key": key, "value": value}))
    except OSError:
        pass  # a cache that cannot be written only costs time
    return value
