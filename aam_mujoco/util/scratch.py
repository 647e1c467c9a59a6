"""Arrays reused from call to call by a hot loop (the guidance step's neighbour query), so that a call touches no
fresh pages: at fleet size numpy's large temporaries come from freshly mapped memory once the C heap has been
trimmed back, a page fault per 4 kB."""

from __future__ import annotations

import numpy as np

__all__ = ["Scratch"]


class Scratch:
    """One growable buffer per name and dtype; what it hands out is a view that the next request of that name
    overwrites (contents undefined), so a caller keeps it only until then."""

    def __init__(self) -> None:
        self._arrays: dict[tuple[str, np.dtype], np.ndarray] = {}

    def take(self, name: str, n: int, dtype: type = float) -> np.ndarray:
        """The first `n` elements of buffer `name` (grown by half again when too short)."""
        key = (name, np.dtype(dtype))
        a = self._arrays.get(key)
        if a is None or a.shape[0] < n:
            a = np.empty(max(n, 3 * (0 if a is None else a.shape[0]) // 2, 64), dtype=dtype)
            self._arrays[key] = a
        return a[:n]
