"""The three task names and their check: one home for both, imported by the tasks, the oracles, the
policies and the loop (this module imports nothing of jetx's but the error type, so any of them can)."""

from __future__ import annotations

from jetx.errors import JetxError

TASKS: tuple[str, ...] = ("follow", "chase", "land")


def check_task(task: object) -> str:
    """`task` if it is one of TASKS, else JetxError listing them."""
    if not isinstance(task, str) or task not in TASKS:
        raise JetxError(f"unknown task {task!r}; tasks are: {', '.join(TASKS)}")
    return task
