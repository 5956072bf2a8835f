"""One in-process cache for things read from files: an entry is reused only while every file it
was made from has the same path, size and modification time (reports read the same model,
session and parameter files many times)."""
from __future__ import annotations

import os
import threading
from typing import Callable, TypeVar

T = TypeVar("T")
_CACHE: dict = {}
_LOCK = threading.Lock()
MAX_ENTRIES = 512


def cached(kind: str, paths, make: Callable[[], T]) -> T:
    """``make()``, or the value it gave for the same ``kind`` and unchanged ``paths``."""
    try:
        key = (kind,) + tuple((str(p), os.stat(p).st_mtime_ns, os.stat(p).st_size) for p in paths)
    except OSError:
        return make()
    with _LOCK:
        if key in _CACHE:
            return _CACHE[key]
    value = make()
    with _LOCK:
        if len(_CACHE) >= MAX_ENTRIES:
            _CACHE.clear()
        _CACHE[key] = value
    return value
