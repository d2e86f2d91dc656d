"""numba's `njit` for the reward-tree kernels, with the compiled code cached on disk where numba can write.

``cache=True`` keeps numba's compile time (a few seconds) to the first process on a machine. numba writes
the cache beside the source, or, in a read-only install, in the user's cache folder (``NUMBA_CACHE_DIR``
or ``~/.cache``); where neither is writable it refuses to decorate, so `cached_njit` then compiles in every
process instead, silently: the kernels and their results are the same, only the start-up is slower.
"""

from __future__ import annotations

from typing import Any, Callable

from numba import njit


def cached_njit(**options: Any) -> Callable[[Callable[..., Any]], Any]:
    """``njit(cache=True, **options)``, or ``njit(**options)`` when no cache folder is writable."""

    def decorate(func: Callable[..., Any]) -> Any:
        try:
            return njit(cache=True, **options)(func)
        except RuntimeError:  # numba: "cannot cache function ...: no locator available"
            return njit(**options)(func)

    return decorate
