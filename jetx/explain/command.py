"""Pick the explanation the options ask for and render it as text, JSON or Markdown.

`jetx explain` (`jetx.commands.explain`) loads a source, calls `explanation` and prints `render`'s text;
Python users call `explanation` on a source to get the report object (`to_text()`, `to_markdown()`,
`to_dict()`).
"""

from __future__ import annotations

import json
from typing import Any, Protocol

from jetx.errors import JetxError
from jetx.explain.compare import compare_leaves
from jetx.explain.counterfactual import MAX_CHANGES, MAX_OPTIONS, explain_step
from jetx.explain.leaf import leaf_trace
from jetx.explain.source import ExplainSource
from jetx.explain.story import story
from jetx.explain.summary import tree_summary
from jetx.jsonable import to_jsonable

FORMATS = ("text", "json", "markdown")


class Report(Protocol):
    """What every explanation returns."""

    def to_text(self) -> str: ...
    def to_markdown(self) -> str: ...
    def to_dict(self) -> dict[str, Any]: ...


def explanation(
    source: ExplainSource,
    leaf: int | None = None,
    compare: tuple[int, int] | None = None,
    traj: int | None = None,
    t: int | None = None,
    counterfactual: bool = False,
    max_changes: int = MAX_CHANGES,
    max_options: int = MAX_OPTIONS,
) -> Report:
    """The report the options select: summary (no target), leaf trace, comparison, story or step.

    Raises:
        JetxError: for combinations that do not make sense (two targets, --t without --traj...).
    """
    targets = [name for name, v in (("--leaf", leaf), ("--compare", compare), ("--traj", traj)) if v is not None]
    if len(targets) > 1:
        raise JetxError(f"choose one of --leaf, --compare, --traj (got {' and '.join(targets)})")
    if t is not None and traj is None:
        raise JetxError("--t needs --traj (the trajectory whose timestep to explain)")
    if counterfactual and t is None:
        raise JetxError("--counterfactual needs --traj and --t (the timestep to change)")
    if leaf is not None:
        return leaf_trace(source, leaf)
    if compare is not None:
        return compare_leaves(source, compare[0], compare[1])
    if traj is not None:
        if t is not None:
            return explain_step(source, traj, t, counterfactual=counterfactual, max_changes=max_changes,
                                max_options=max_options)
        return story(source, traj)
    return tree_summary(source)


def render(report: Report, fmt: str = "text") -> str:
    """A report as text, JSON (indented, NaN as null) or Markdown."""
    if fmt == "text":
        return report.to_text()
    if fmt == "markdown":
        return report.to_markdown()
    if fmt == "json":
        return json.dumps(to_jsonable(report.to_dict()), indent=1, allow_nan=False)
    raise JetxError(f"unknown format {fmt!r}; formats are: {', '.join(FORMATS)}")
