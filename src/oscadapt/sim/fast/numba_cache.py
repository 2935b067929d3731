"""numba's on-disk cache, made to treat an entry it cannot read as a miss.

The fast engine's functions are compiled with ``cache=True``: numba keeps them in ``.nbi``
(index) and ``.nbc`` (data) files beside their source (the integrator's in this package's
``__pycache__``, each loop module's in the cache folder of :mod:`.codegen`). numba trusts those
files: a truncated, empty or overwritten one raises ``UnpicklingError`` or ``EOFError`` from
inside the decorator or the first call, in every process, until someone deletes it.
:func:`install` wraps numba's two readers of those files so that an entry that cannot be read
(or reads as anything but an index) is a cache miss: numba compiles the function again and
rewrites the entry, and a :class:`~oscadapt.errors.CacheWarning` names the file. A cache that
is fine is read exactly as before.
"""

from __future__ import annotations

import warnings

from numba.core import caching

from ...errors import CacheWarning


#: The files warned about in this process (numba reads an index twice, to load and to save).
_WARNED: set[str] = set()


def _warn(path: str, exc: BaseException) -> None:
    if path in _WARNED:
        return
    _WARNED.add(path)
    text = " ".join(str(exc).split())[:200]
    warnings.warn(f"numba's compiled-code cache file {path} cannot be read ({type(exc).__name__}: "
                  f"{text}); compiling again and rewriting it", CacheWarning, stacklevel=2)


def install() -> None:
    """Make a numba cache entry that cannot be read a miss (once per process; numba's readers
    are kept and called first)."""
    index_file, cache = caching.IndexDataCacheFile, caching.Cache
    if getattr(index_file, "_oscadapt_guarded", False):
        return
    load_index, load_overload = index_file._load_index, cache._load_overload

    def _load_index(self) -> dict:
        try:
            overloads = load_index(self)
        except Exception as exc:  # noqa: BLE001 -- any unreadable index is a miss
            _warn(self._index_path, exc)
            return {}
        if not isinstance(overloads, dict):
            _warn(self._index_path, TypeError(f"an index of type {type(overloads).__name__}"))
            return {}
        return overloads

    def _load_overload(self, sig, target_context):
        try:
            return load_overload(self, sig, target_context)
        except Exception as exc:  # noqa: BLE001 -- any unreadable entry is a miss
            _warn(getattr(self._cache_file, "_index_path", self._cache_path), exc)
            return None

    index_file._load_index = _load_index
    cache._load_overload = _load_overload
    index_file._oscadapt_guarded = True
