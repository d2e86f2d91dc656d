"""Versions of jetx and the libraries that shape its results, recorded in run stores and reports."""

from __future__ import annotations

import platform
import subprocess
from functools import lru_cache
from importlib import metadata
from pathlib import Path

_LIBRARIES = ("jsbsim", "torch", "numpy", "scipy", "numba", "gymnasium", "networkx")


@lru_cache(maxsize=1)
def source_commit() -> str:
    """The git commit jetx is imported from, '+dirty' appended when tracked files under jetx/ differ
    from it; 'unknown' outside a git checkout (an installed wheel) or without git."""
    root = Path(__file__).resolve().parent
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "diff", "--quiet", "HEAD", "--", "."],
                               capture_output=True, timeout=10).returncode != 0
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head + ("+dirty" if dirty else "") if head else "unknown"


def versions() -> dict[str, str]:
    """Return {'jetx': ..., 'jetx_commit': ..., 'python': ..., 'jsbsim': ..., ...}; a missing library
    reads 'not installed'."""
    from jetx import __version__

    out = {"jetx": __version__, "jetx_commit": source_commit(), "python": platform.python_version()}
    for lib in _LIBRARIES:
        try:
            out[lib] = metadata.version(lib)
        except metadata.PackageNotFoundError:
            out[lib] = "not installed"
    return out
