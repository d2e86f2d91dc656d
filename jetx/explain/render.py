"""Small formatting helpers shared by the explanation reports (numbers, id ranges, tables).

Every report formats numbers through these functions so that the text, Markdown and JSON forms of one
explanation agree digit for digit where a test compares them.
"""

from __future__ import annotations

import math
from typing import Iterable, Sequence

REWARD_DIGITS = 2  # decimals of rewards, returns and g in text output


def signed(value: float | None, digits: int = REWARD_DIGITS) -> str:
    """'+3.10' / '-9.40'; '-' for a missing value."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    return f"{value:+.{digits}f}"


def oracle_note(value: float | None, sep: str = " ") -> str:
    """' (oracle -9.40)' after a predicted reward or return; '' when the oracle's is unknown."""
    return "" if value is None else f"{sep}(oracle {signed(value)})"


def pct(share: float) -> str:
    """A share in [0, 1] as '42.9%'."""
    return f"{100.0 * share:.1f}%"


def id_ranges(ids: Iterable[int], max_pieces: int = 6) -> str:
    """Compact description of a set of integer ids: '0..5, 7, 9..20' (longer lists are shortened).

    Used by error messages that list the valid range, where ids need not be contiguous.
    """
    values = sorted(set(int(i) for i in ids))
    if not values:
        return "none"
    pieces: list[str] = []
    start = prev = values[0]
    for v in values[1:] + [None]:  # type: ignore[list-item]
        if v is not None and v == prev + 1:
            prev = v
            continue
        pieces.append(str(start) if start == prev else f"{start}..{prev}")
        if v is not None:
            start = prev = v
    if len(pieces) > max_pieces:
        pieces = pieces[: max_pieces - 1] + ["...", pieces[-1]]
    return ", ".join(pieces)


def step_range(t0: int, t1: int) -> str:
    """'t=4-15' for a range of timesteps, 't=17' for a single one."""
    return f"t={t0}" if t0 == t1 else f"t={t0}-{t1}"


def text_table(header: Sequence[str], rows: Sequence[Sequence[str]], indent: str = "  ") -> list[str]:
    """Left-aligned first column, right-aligned others, padded to the widest cell."""
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]

    def line(cells: Sequence[str]) -> str:
        out = [str(c).ljust(w) if i == 0 else str(c).rjust(w) for i, (c, w) in enumerate(zip(cells, widths))]
        return (indent + "  ".join(out)).rstrip()

    return [line(header), *[line(r) for r in rows]]


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    """A GitHub-flavoured Markdown table (pipes in cells escaped)."""

    def esc(cell: str) -> str:
        return str(cell).replace("|", "\\|")

    lines = ["| " + " | ".join(esc(h) for h in header) + " |", "|" + "|".join(" --- " for _ in header) + "|"]
    lines += ["| " + " | ".join(esc(c) for c in r) + " |" for r in rows]
    return lines
