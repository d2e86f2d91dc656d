"""A run whose stored names are attacks on the pages that show them (for the escaping tests of the web pages).

Every name a page shows comes from the run: its folder name, config values (`task`, the loop's
annotator) and the reward tree's feature names. Each payload here tries another way into viser's
markdown: raw HTML that runs script (an ``<iframe srcdoc>``, an ``<img onerror>``), a ``javascript:``
markdown link, a newline and a code fence that close the story's code block, a backtick that closes a
code span. Each would set ``window.pwned`` (or draw an element) if it got through.
"""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

from jetx.trainer.flight.features import FEATURE_NAMES
from jetx.trainer.loop.store import RunStore
from jetx.trainer.reward.tree import RewardTree
from jetx.viz.scene.sample_run import make_sample_run

FOLDER = 'r <img src=x onerror="window.pwned=1"> [a](javascript:window.pwned=2) \n```\n<b>folder'  # no '/'
TASK = '<iframe srcdoc="<script>parent.pwned=3</script>"></iframe> **task**'
LOOP_ANNOTATOR = "<img src=x onerror=window.pwned=4>"
FEATURES = {
    "alt": "alt\n```\n<img src=x onerror=window.pwned=5>",
    "dist": "<iframe srcdoc='<script>parent.pwned=6</script>'></iframe>",
    "los_error": "[click](javascript:window.pwned=7)",
    "closing_speed": "`x` <b>bold</b> |a|b|",
    "abs_roll": "</code></pre><script>window.pwned=8</script>",
}
# What must never appear in the page's DOM as an element made from a name.
TAGS = ("iframe", "img", "script", "a", "b")


def make_hostile_run(parent: Path) -> Path:
    """A synthetic Chase run in `parent / FOLDER`: config task `TASK`, a loop annotator, and a last
    reward-tree update over the same tree with the features renamed to `FEATURES`' payloads."""
    run = make_sample_run(parent / FOLDER, "chase", n_trajectories=6, seed=11)
    with RunStore.open(run) as store:
        _, tree = store.tree_for(None)
        config = dict(store.config)
    assert tree is not None
    names = tuple(FEATURES.get(n, n) for n in FEATURE_NAMES)
    hostile = RewardTree(names, tree.feature, tree.threshold, tree.left, tree.right, tree.value,
                         provenance=tree.provenance, fit_info=tree.fit_info)
    with RunStore.open(run, readonly=False) as store:
        store.add_update(6, "tree", tree=hostile, info={"hostile": True})
    config.update(task=TASK, train={"annotator": LOOP_ANNOTATOR})
    con = sqlite3.connect(run / "run.sqlite")
    try:
        with con:
            con.execute("UPDATE meta SET value = ? WHERE key = 'config'", (json.dumps(config, sort_keys=True),))
    finally:
        con.close()
    return run
