"""`jetx label`: a browser labelling session over a run, one viser page per annotator.

Layout of the process: one `jetx.label.app.LabelApp` (a viser server on a private Unix socket,
`jetx.web.backend`) per annotator, and `jetx.label.proxy.TokenProxy` on the public ``host:port`` as the only
listener: it refuses requests from other sites (`jetx.web.guard`), routes each browser to its annotator and,
in token mode, checks the per-session token (always off loopback, `jetx.web.net.is_loopback`). While a
`jetx train --annotator human` loop waits on labels, its pairs come first in the queue and the page says
so; when they are answered it says that it waits for the loop to fly the next episode.

Several annotators, in this process or others, write to one run safely: every store access is a
short-lived connection and every answer one transaction (`jetx.label.answers`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

from jetx.errors import JetxError
from jetx.label import answers as A
from jetx.label.app import LabelApp
from jetx.label.proxy import Route, TokenProxy, new_token
from jetx.label.queue import MODES
from jetx.trainer.loop.annotators import check_annotator
from jetx.trainer.loop.query import check_strategy
from jetx.trainer.loop.store import RunStore
from jetx.web.net import check_port_free, is_loopback, shared_url_host

DEFAULT_PORT = 8090


def check_run(run: str | Path) -> Path:
    """The run folder if it can be labelled; JetxError otherwise (missing, not a run, < 2 trajectories).

    A run that `jetx train --annotator human` is making may start with fewer: its pairs arrive as it flies.
    """
    with RunStore.open(run, readonly=True) as store:
        n = store.n_trajectories()
        human_loop = A.loop_annotator(store.config) not in (None, "oracle")
        path = store.path.parent
    if n < 2 and not human_loop:
        raise JetxError(f"{path}: the run has {n} trajector{'y' if n == 1 else 'ies'}; labelling needs at least two")
    return path


class LabelSession:
    """Labelling pages for several annotators behind one proxy (what `jetx label` runs).

    Args:
        run: the run folder.
        annotators: one or more annotator names (duplicates are an error).
        host, port: where browsers connect (port 0: any free port).
        mode, budget, query: queue settings shared by all annotators.
        require_token: demand a per-session token (None: only when `host` is not loopback).
        app_options: passed to each `LabelApp` (fps, poll_s, min_answer_s).
    """

    def __init__(self, run: str | Path, annotators: Sequence[str], host: str = "127.0.0.1",
                 port: int = DEFAULT_PORT, mode: str = "online", budget: int | None = None,
                 require_token: bool | None = None, query: str = "random", **app_options: Any) -> None:
        names = [check_annotator(n) for n in annotators]
        if not names:
            raise JetxError("give at least one --annotator")
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise JetxError(f"annotator {dup[0]!r} is given twice")
        if mode not in MODES:
            raise JetxError(f"unknown --queue {mode!r}; queues are: {', '.join(MODES)}")
        if budget is not None and budget < 1:
            raise JetxError(f"--budget must be >= 1, got {budget}")
        check_strategy(query)
        self.run_dir = check_run(run)
        check_port_free(host, port)
        self.host = host
        self.require_token = (not is_loopback(host)) if require_token is None else bool(require_token)
        if not is_loopback(host) and not self.require_token:
            raise JetxError(f"--host {host} is not loopback: a labelling session there always needs its token")
        self.apps: dict[str, LabelApp] = {}
        try:
            for name in names:
                self.apps[name] = LabelApp(self.run_dir, name, mode=mode, budget=budget, query=query, **app_options)
            self.tokens = {name: new_token() for name in names}
            routes = [Route(name, self.tokens[name] if self.require_token else name, app.backend)
                      for name, app in self.apps.items()]
            self.proxy = TokenProxy(host, port, routes, self.require_token, title=f"jetx label: {self.run_dir.name}")
            self.proxy.start()
        except BaseException:
            for app in self.apps.values():
                app.stop()
            raise
        self.port = self.proxy.port

    def urls(self) -> dict[str, str]:
        """The address each annotator opens (a wildcard host is shown as this machine's name)."""
        shown = shared_url_host(self.host)
        return {r.annotator: self.proxy.entry_url(r, host=shown) for r in self.proxy.routes}

    @property
    def answers_this_session(self) -> int:
        """Answers saved by all pages since the session started."""
        return sum(app.answers_this_session for app in self.apps.values())

    def stop(self) -> None:
        """Stop the proxy, then every page."""
        self.proxy.stop()
        for app in self.apps.values():
            app.stop()

    def __enter__(self) -> "LabelSession":
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
