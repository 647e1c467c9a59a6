"""Shared numba helpers of the compiled kernels (physics.kernels, safety.kernel): ``compiled``, the one decorator
they all use, and numpy's NaN-propagating ``maximum`` / ``minimum`` on scalars (bit-identical to numpy).

``compiled`` compiles on first use and caches the machine code (``cache=True``: next to the module, else in
NUMBA_CACHE_DIR or the user's cache folder), with IEEE division (``error_model="numpy"``) and no fast-math. Where no
cache folder can be written (a read-only install) it compiles without caching and warns once, in one line; a
damaged cache entry (a truncated ``.nbi`` index or ``.nbc`` data file) is deleted, so that numba recompiles it.
See docs/physics.md ("Compiled kernels").
"""

from __future__ import annotations

import pickle
import pickletools
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

from numba import njit

__all__ = ["NumbaCacheWarning", "compiled", "nan_max", "nan_min"]

NO_CACHE = ("no writable numba cache folder (the package's folder, NUMBA_CACHE_DIR and the user's cache are "
            "read-only): compiling without a cache, so every run compiles again")


class NumbaCacheWarning(RuntimeWarning):
    """The compiled kernels run uncached (no writable cache folder)."""


def _complete_pickles(data: bytes, count: int) -> bool:
    """Whether `data` holds `count` whole pickle streams one after the other (read, never unpickled)."""
    import io

    stream = io.BytesIO(data)
    try:
        for _ in range(count):
            for _op in pickletools.genops(stream):
                pass
    except Exception:  # noqa: BLE001 - any malformed opcode stream is damage
        return False
    return True


def _drop_damaged(dispatcher: Any) -> None:
    """Deletes this function's cache index and data files when one of them is truncated or unreadable."""
    cache_file = dispatcher._cache._cache_file
    index = Path(cache_file._index_path)
    if not index.is_file():
        return
    try:
        raw = index.read_bytes()
        ok = _complete_pickles(raw, 2)
        if ok:
            with index.open("rb") as f:
                pickle.load(f)
                _stamp, overloads = pickle.loads(f.read())
            ok = all(_complete_pickles(Path(cache_file._data_path(name)).read_bytes(), 1)
                     for name in overloads.values() if Path(cache_file._data_path(name)).is_file())
    except Exception:  # noqa: BLE001 - an index that cannot be read back is damage
        ok = False
    if not ok:
        for path in index.parent.glob(index.name[:-len(".nbi")] + ".*"):
            path.unlink(missing_ok=True)


def compiled(**options: Any) -> Callable[[Callable], Any]:
    """numba.njit(cache=True, error_model="numpy", **options), uncached (one warning) where no cache folder can be
    written, a damaged cache entry dropped first."""
    options.setdefault("error_model", "numpy")

    def wrap(fn: Callable) -> Any:
        try:
            dispatcher = njit(cache=True, **options)(fn)
        except RuntimeError as err:
            if "no locator available" not in str(err):
                raise
            warnings.warn_explicit(NO_CACHE, NumbaCacheWarning, "numba cache", 0, module=__name__,
                                   registry=globals().setdefault("__warningregistry__", {}))
            return njit(cache=False, **options)(fn)
        _drop_damaged(dispatcher)
        return dispatcher

    return wrap


@compiled(inline="always")
def nan_max(a: float, b: float) -> float:
    """numpy.maximum on scalars: NaN if either is NaN, the second operand on a tie."""
    return a if (a > b or a != a) else b


@compiled(inline="always")
def nan_min(a: float, b: float) -> float:
    """numpy.minimum on scalars: NaN if either is NaN, the second operand on a tie."""
    return a if (a < b or a != a) else b
