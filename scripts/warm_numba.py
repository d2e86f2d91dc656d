"""Compile jetx's numba kernels into numba's cache (run by scripts/install.sh; safe to re-run).

Usage: python scripts/warm_numba.py

Prints one line per warm-up and a count of the kernels compiled now and found cached; exits 0 even when a
warm-up failed or caching is unavailable (later processes then compile for themselves).
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def main() -> int:
    try:
        from jetx.trainer.warmup import cache_report, compile_kernels

        for name, status in compile_kernels().items():
            print(f"numba warm-up: {name}: {status}")
        report = cache_report()
    except Exception as exc:  # an optimisation only: never fail the install
        print(f"numba warm-up skipped: {type(exc).__name__}: {exc}".splitlines()[0])
        return 0
    compiled = sum(v == "compiled" for v in report.values())
    loaded = sum(v == "loaded" for v in report.values())
    print(f"numba warm-up: {compiled} kernels compiled into the cache now, {loaded} found cached")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
