"""The experts section of `jetx report`: `jetx.explain.experts`' comparison of a run's annotators as HTML."""

from __future__ import annotations

import html
import math
from pathlib import Path

from jetx.explain.experts import compare_experts, percent
from jetx.trainer.loop.store import RunStore


def experts_html(run: str | Path) -> str | None:
    """The experts section of `jetx report` (None when the run has fewer than two annotators)."""
    with RunStore.open(run, readonly=True) as store:
        names = list(dict.fromkeys(store.preferences().annotator))
    if len(names) < 2:
        return None
    rep = compare_experts(run)
    esc = html.escape
    parts = ["<p class=\"caption\">Each annotator of this run as an expert with their own reward tree (fitted on "
             "their answers alone): agreement with each other, each tree's agreement with everyone's answers, "
             "self-contradictions, and Bradley-Terry temperature against their own tree (see "
             "<code>jetx experts</code>).</p>"]
    head = "".join(f"<th>{esc(t)}</th>" for t in ["expert", "answers", "strict", "leaves", "repeats contradicted",
                                                   "cyclic triangles", "beta / std(G)"])
    rows = []
    for x in rep.experts:
        c, t = rep.consistency[x], rep.temperature[x]
        rel = "-" if t.beta_rel is None else ("inf" if math.isinf(t.beta_rel) else f"{t.beta_rel:.3g}")
        rows.append("<tr>" + "".join(f"<td>{esc(str(v))}</td>" for v in [
            x, rep.n_answers[x], rep.n_strict[x], rep.tree_leaves[x] or "-",
            f"{c.n_repeat_contradictions} of {c.n_repeated}", f"{c.n_cyclic} of {c.n_triangles}", rel]) + "</tr>")
    parts.append(f"<table class=\"kv\"><tr>{head}</tr>{''.join(rows)}</table>")
    trees = [x for x in rep.experts if rep.tree_leaves[x] is not None]
    head = "<th>answers \\ tree of</th>" + "".join(f"<th>{esc(t)}</th>" for t in trees)
    rows = []
    for i in rep.experts:
        cells = []
        for j in trees:
            n, k = rep.tree_agreement[i][j]
            cells.append(f"<td>{percent(k / n if n else None)} of {n}</td>")
        rows.append(f"<tr><th>{esc(i)}</th>{''.join(cells)}</tr>")
    parts.append(f"<h3>Tree agreement</h3><table class=\"kv\"><tr>{head}</tr>{''.join(rows)}</table>")
    pair_rows = []
    for k, i in enumerate(rep.experts):
        for j in rep.experts[k + 1:]:
            a = rep.agreement[i][j]
            pair_rows.append(f"<tr><td>{esc(i)} / {esc(j)}</td><td>{a.n_common}</td><td>{percent(a.rate)}</td>"
                             f"<td>{a.n_strict}</td><td>{percent(a.strict_rate)}</td></tr>")
    parts.append("<h3>Agreement on pairs both answered</h3><table class=\"kv\"><tr><th>experts</th><th>common</th>"
                 "<th>same verdict</th><th>both strict</th><th>same direction</th></tr>" + "".join(pair_rows)
                 + "</table>")
    for key, rules in rep.differences.items():
        if rules:
            items = "".join(
                f"<li><code>{esc(r.rule)}</code> ({esc(r.tree_of)}'s leaf, {100 * r.share:.0f}% of timesteps): "
                + ", ".join(f"{esc(n)} {v:+.2f}" for n, v in r.reward_of.items()) + "</li>" for r in rules)
            parts.append(f"<h3>Where the trees differ most: {esc(key)}</h3><ul>{items}</ul>")
    return "\n".join(parts)
