"""Hostile names from a run store (folder name, config task, feature names) through every page and file
the report, diagrams, replays and explanations make: parsed back by each medium's parser, no live markup,
no forged lines, no control characters.

Each medium is rendered twice, from a run with hostile names and from the same run with plain names, so
"nothing created from a payload" reads as "the same elements, tags and lines as the plain run".
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import unicodedata
import xml.etree.ElementTree as ET
from collections import Counter
from html.parser import HTMLParser
from pathlib import Path

import pytest
from markdown_it import MarkdownIt

from jetx import escape
from jetx.trainer.flight.features import FEATURE_NAMES
from jetx.trainer.reward.tree import LinearLeaves, RewardTree
from viz_runs import chase_tree, make_run

# Feature names (any text a tree JSON or a store may hold within jetx.limits.check_feature_name: at most
# MAX_FEATURE_NAME_CHARS characters, no lone surrogates; longer or broken names are refused on load) ...
HOSTILE_FEATURES = {
    "alt": "<script>alert(1)</script>",
    "dist": "<img src=x onerror=alert(1)>\n```\n<iframe srcdoc=\"<script>parent.alert(2)</script>\"></iframe>",
    "los_error": "\" onmouseover=\"alert(3)\" ' x='\x1b[2J\x1b]0;owned\x07 [a](javascript:alert(4)) %{x} $x$",
    "closing_speed": "a,b\\N\\G\\\"\r\nleaf 9: forged <b>bold</b> " + "L" * 200,
}
# ... the config's task, and a run folder name (no '/', which a folder name cannot hold).
HOSTILE_TASK = "<iframe srcdoc=\"<script>alert(5)</script>\">\n```\n\x1b[31m,\\N"
HOSTILE_RUN = "<img src=x onerror=alert(6)> \"' ```[l](javascript:x) \x1b[2J,\\N\udcff"
LIVE = ("script", "img", "iframe")


def _names(hostile: bool) -> list[str]:
    return [HOSTILE_FEATURES.get(n, n) if hostile else n for n in FEATURE_NAMES]


def _with_names(tree: RewardTree, names: list[str]) -> RewardTree:
    """The tree with other feature names, and a linear leaf (a formula and clip range naming features)."""
    lin = LinearLeaves.constant(tree.n_nodes, 1)
    leaf_node = tree.leaf_node(4)
    lin.feature[leaf_node, 0] = FEATURE_NAMES.index("dist")
    lin.slope[leaf_node, 0] = -0.03
    lin.centre[leaf_node, 0] = 60.0
    lin.low[leaf_node, 0], lin.high[leaf_node, 0] = 43.3, 73.0
    return RewardTree(names, tree.feature, tree.threshold, tree.left, tree.right, tree.value, linear=lin,
                      provenance=tree.provenance, fit_info=tree.fit_info)


def _make(folder: Path, hostile: bool) -> Path:
    """A finished Chase-like run (tests/viz_runs.py), its names replaced by payloads when `hostile`."""
    run = make_run(folder, seed=1, n_traj=9, T=12)
    from jetx.trainer.loop.store import RunStore

    with RunStore.open(run) as store:
        tree = store.reward_tree()
    named = _with_names(tree if tree.n_leaves > 1 else chase_tree(), _names(hostile))
    task = HOSTILE_TASK if hostile else "plain-task"  # neither has an oracle: the same lines follow
    # a second store on the same trajectories: its config, and one update with the renamed tree
    target = folder.parent / ((HOSTILE_RUN if hostile else "plain-run") + "-x")
    with RunStore.open(run, readonly=True) as src, RunStore.create(target, {**src.config, "task": task}) as dst:
        for i, traj in zip(src.trajectory_ids(), src.trajectories()):
            dst.add_trajectory(traj, episode=traj.info.get("episode"), leaf_ids=named.apply(traj.features))
        prefs = src.preferences()
        for a, b, p in zip(prefs.a, prefs.b, prefs.p):
            dst.add_preference(int(a), int(b), float(p), "oracle", episode=0)
        dst.add_update(0, "tree", tree=named, loss_01=0.2)
        dst.put_metrics(0, {"orr": 0.5, "n_leaves": named.n_leaves})
        dst.set_status("finished")
    return target


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("hostile")
    return {"plain": _make(base / "plain-src", False), "hostile": _make(base / "hostile-src", True)}


def _controls(text: str) -> Counter[str]:
    return Counter(ch for ch in text if ch != "\n" and unicodedata.category(ch) in ("Cc", "Cs", "Zl", "Zp"))


def _no_controls(text: str) -> None:
    bad = _controls(text)
    assert not bad, f"control characters {sorted(bad)!r} in output"
    text.encode("utf-8")


# -- the report: HTML, plotly text, inline SVG ------------------------------------------------------


class _Elements(HTMLParser):
    """Every element and attribute of a page as the browser's tokenizer sees them."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.tags: Counter[str] = Counter()
        self.attrs: list[tuple[str, str, str]] = []
        self.text: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags[tag] += 1
        self.attrs += [(tag, k, v or "") for k, v in attrs]

    def handle_data(self, data: str) -> None:
        self.text.append(data)


def _parse(page: str) -> _Elements:
    p = _Elements()
    p.feed(page)
    p.close()
    return p


@pytest.fixture(scope="module")
def reports(runs: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    from jetx.viz.report import build_report

    out = tmp_path_factory.mktemp("reports")
    pages = {}
    for kind, run in runs.items():
        names = _names(kind == "hostile")
        path = build_report(run, out / f"{kind}.html", traj=[2], features=[names[FEATURE_NAMES.index("dist")],
                                                                            names[FEATURE_NAMES.index("alt")]])
        pages[kind] = Path(path).read_text(encoding="utf-8")
    return pages


def test_report_has_no_element_or_attribute_from_a_name(reports: dict[str, str]) -> None:
    plain, hostile = _parse(reports["plain"]), _parse(reports["hostile"])
    for tag in LIVE:
        assert hostile.tags[tag] == plain.tags[tag], f"<{tag}> made from a name"
    assert hostile.tags == plain.tags
    assert not [a for a in hostile.attrs if a[1].startswith("on")], "event-handler attribute from a name"
    assert sorted(k for _, k, _ in hostile.attrs) == sorted(k for _, k, _ in plain.attrs)
    # plotly.js, embedded in the page, holds tabs and a few control characters of its own
    assert _controls(reports["hostile"]) == _controls(reports["plain"])
    reports["hostile"].encode("utf-8")
    shown = "".join(hostile.text)
    for name in (HOSTILE_FEATURES["alt"], HOSTILE_RUN):  # the names are there, as text
        assert escape.printable(name) in shown


# plotly.js's own markup rule (src/lib/svg_text_utils.js): text splits at <...>, tags it knows become SVG
_PLOTLY_SPLIT = re.compile(r"(<[^<>]*>)")
_PLOTLY_TAG = re.compile(r"<(/?)([^ >]*)(\s+(.*))?>", re.I)
_PLOTLY_MARKUP = {"sup", "sub", "s", "u", "b", "i", "a", "span", "em", "br"}


def _strings(obj: object, key: str = "") -> list[tuple[str, str]]:
    if isinstance(obj, dict):
        return [s for k, v in obj.items() for s in _strings(v, k)]
    if isinstance(obj, (list, tuple)):
        return [s for v in obj for s in _strings(v, key)]
    return [(key, obj)] if isinstance(obj, str) else []


def _plotly_markup(fig: object) -> Counter[str]:
    """Tags plotly would draw, %{...} template fields and $ math of every text in a figure."""
    seen: Counter[str] = Counter()
    for key, text in _strings(fig.to_plotly_json()):  # type: ignore[attr-defined]
        for part in _PLOTLY_SPLIT.split(text):
            m = _PLOTLY_TAG.fullmatch(part)
            if m and m.group(2).lower() in _PLOTLY_MARKUP | {"extra"}:
                seen[m.group(1) + m.group(2).lower()] += 1
        seen.update(f"%{{{f}}}" for f in re.findall(r"%\{([^}]*)\}", text) if key == "hovertemplate")
        seen["$"] += text.count("$")
    return seen


def test_plotly_figures_draw_no_markup_from_a_name(runs: dict[str, Path]) -> None:
    from jetx.viz import plots
    from jetx.viz.report_data import load_report_data

    figs = {}
    for kind, run in runs.items():
        data = load_report_data(run)
        names = _names(kind == "hostile")
        pair = [names[FEATURE_NAMES.index("dist")], names[FEATURE_NAMES.index("alt")]]
        figs[kind] = [plots.learning_curves(data), plots.reward_scatter(data), plots.reward_timeline(data, 2),
                      plots.trajectory_plot(data, features=pair, highlight=[2]),
                      plots.partition_plot(data, pair, highlight=[2])]
    for plain, hostile in zip(figs["plain"], figs["hostile"]):
        assert _plotly_markup(hostile) == _plotly_markup(plain)
        for _, text in _strings(hostile.to_plotly_json()):
            _no_controls(text)


# -- diagrams: DOT source and SVG -------------------------------------------------------------------


def _dot_objects(source: str) -> list[dict]:
    out = subprocess.run(["dot", "-Tjson"], input=source, capture_output=True, text=True, check=True).stdout
    return json.loads(out).get("objects", [])


def test_dot_and_svg_keep_names_inside_their_labels(runs: dict[str, Path], tmp_path: Path) -> None:
    from jetx.viz.trees import render_tree

    shapes = {}
    for kind, run in runs.items():
        source = render_tree(run)
        assert isinstance(source, str)
        objects = _dot_objects(source)
        shapes[kind] = sorted((o.get("name"), o.get("shape")) for o in objects)
        svg = Path(render_tree(run, tmp_path / f"{kind}.svg")).read_text(encoding="utf-8")
        root = ET.fromstring(svg)  # well-formed XML
        tags = Counter(el.tag.split("}")[-1] for el in root.iter())
        assert not set(tags) & {"script", "img", "iframe", "foreignObject"}
        assert not [k for el in root.iter() for k in el.attrib if k.split("}")[-1].startswith("on")]
        shapes[kind + "-svg"] = tags
        if kind == "hostile":
            _no_controls(source.replace("\t", " "))  # DOT indents with tabs
            texts = " ".join(t for el in root.iter() for t in (el.text,) if t)
            assert escape.printable(HOSTILE_FEATURES["alt"]) in texts
            title = json.loads(subprocess.run(["dot", "-Tjson"], input=source, capture_output=True, text=True,
                                              check=True).stdout)["label"]
            assert escape.printable(HOSTILE_RUN) in title.replace("\\\\", "\\").replace('\\"', '"')
    assert shapes["hostile"] == shapes["plain"], "nodes or edges made from a name"
    assert shapes["hostile-svg"] == shapes["plain-svg"]


# -- replays: ACMI and Rerun ------------------------------------------------------------------------


def test_acmi_fields_read_back(runs: dict[str, Path], tmp_path: Path) -> None:
    from jetx.viz.scene.acmi import read_acmi, write_acmi
    from jetx.viz.scene.run_view import load_run_view

    files = {}
    for kind, run in runs.items():
        files[kind] = Path(write_acmi(load_run_view(run), [1, 2], tmp_path / f"{kind}.acmi")).read_text("utf-8")
    assert len(files["hostile"].splitlines()) == len(files["plain"].splitlines()), "a line forged by a name"
    _no_controls(files["hostile"])
    plain, hostile = read_acmi(files["plain"]), read_acmi(files["hostile"])
    assert set(hostile.globals) == set(plain.globals) and len(hostile.events) == len(plain.events)
    assert escape.printable(HOSTILE_RUN) in hostile.globals["Title"]
    assert escape.printable(HOSTILE_TASK) in hostile.globals["Title"]
    assert any(escape.printable(HOSTILE_FEATURES["alt"]) in e for _, e in hostile.events)


def test_rerun_entities_and_texts(runs: dict[str, Path], tmp_path: Path) -> None:
    pytest.importorskip("rerun")
    from rerun.chunk import RrdReader

    from jetx.viz.scene.rerun_export import write_rrd
    from jetx.viz.scene.run_view import load_run_view

    entities = {}
    for kind, run in runs.items():
        out = Path(write_rrd(load_run_view(run), [2], tmp_path / f"{kind}.rrd"))
        chunks = list(RrdReader(out).stream())
        entities[kind] = {c.entity_path for c in chunks}
        if kind == "hostile":
            batches = [c.to_record_batch() for c in chunks]
            texts = [s for b in batches for col in b.columns if "string" in str(col.type) or "utf8" in str(col.type)
                     for s in _flat(col.to_pylist()) if isinstance(s, str)]
            assert any(escape.printable(HOSTILE_FEATURES["alt"]) in t for t in texts)
            assert any(t.startswith("### Trajectory 2") for t in texts), "the story document was not logged"
            for text in texts:
                _no_controls(text)
    assert len(entities["hostile"]) == len(entities["plain"]), "an entity path split or merged by a name"
    features = sorted(e for e in entities["hostile"] if "/features/" in e)
    assert len(features) == len([e for e in entities["plain"] if "/features/" in e])


def _flat(values: list) -> list:
    out = []
    for v in values:
        out += _flat(v) if isinstance(v, list) else [v]
    return out


# -- explanations: text, Markdown, JSON -------------------------------------------------------------


def _reports(run: Path, hostile: bool) -> dict[str, object]:
    from jetx.explain.command import explanation
    from jetx.explain.source import load_source
    from jetx.explain.verify import verify

    source = load_source(run)
    return {
        "summary": explanation(source), "leaf": explanation(source, leaf=4),
        "compare": explanation(source, compare=(4, 5)), "story": explanation(source, traj=2),
        "step": explanation(source, traj=2, t=3, counterfactual=True),
        "verify": verify(source, ["speed < 12"]),
    }


@pytest.fixture(scope="module")
def explained(runs: dict[str, Path]) -> dict[str, dict[str, object]]:
    return {kind: _reports(run, kind == "hostile") for kind, run in runs.items()}


@pytest.mark.parametrize("kind", ["summary", "leaf", "compare", "story", "step", "verify"])
def test_explain_text_has_no_controls_and_no_forged_lines(explained: dict, kind: str) -> None:
    from jetx.explain.command import render

    plain, hostile = render(explained["plain"][kind], "text"), render(explained["hostile"][kind], "text")
    _no_controls(hostile)
    assert len(hostile.splitlines()) == len(plain.splitlines()), "a line forged by a name"
    assert escape.printable(HOSTILE_FEATURES["alt"]) in hostile or kind == "verify"
    json.loads(render(explained["hostile"][kind], "json"))


def _markdown_shape(text: str) -> Counter[str]:
    tokens = MarkdownIt("commonmark", {"html": True}).enable("table").parse(text)
    shape: Counter[str] = Counter()
    for tok in tokens:
        for t in [tok, *(tok.children or [])]:
            if t.type not in ("text", "softbreak", "inline"):
                shape[t.type] += 1
    return shape


@pytest.mark.parametrize("kind", ["summary", "leaf", "compare", "story", "step", "verify"])
def test_explain_markdown_has_no_markup_from_a_name(explained: dict, kind: str) -> None:
    from jetx.explain.command import render

    plain, hostile = render(explained["plain"][kind], "markdown"), render(explained["hostile"][kind], "markdown")
    _no_controls(hostile)
    assert _markdown_shape(hostile) == _markdown_shape(plain)
    assert len(hostile.splitlines()) == len(plain.splitlines())


def test_tree_text_export_is_one_line_per_node(runs: dict[str, Path]) -> None:
    from jetx.trainer.loop.store import RunStore
    from jetx.trainer.reward.export import export_text

    lines = {}
    for kind, run in runs.items():
        with RunStore.open(run, readonly=True) as store:
            lines[kind] = export_text(store.reward_tree()).splitlines()
    assert len(lines["hostile"]) == len(lines["plain"])
    _no_controls("\n".join(lines["hostile"]))


def test_run_folder_with_undecodable_bytes_is_shown(tmp_path: Path) -> None:
    """A folder name that is not UTF-8 (as os.fsdecode gives it) still makes a valid UTF-8 report."""
    from jetx.viz.report import build_report

    run = make_run(tmp_path / os.fsdecode(b"run-\xff\xfe"), seed=2, n_traj=6, T=8)
    page = Path(build_report(run, tmp_path / "r.html", traj=[1], features="dist,alt")).read_text("utf-8")
    assert "run-\\udcff\\udcfe" in page


def test_a_name_over_dots_label_limit_is_one_error(tmp_path: Path, capfd: pytest.CaptureFixture) -> None:
    from jetx.errors import JetxError
    from jetx.viz.trees import render_tree

    tree = RewardTree(["x" * 16384, "b"], [0, -1, -1], [1.0, float("nan"), float("nan")], [1, -1, -1],
                      [2, -1, -1], [0.0, 1.0, 2.0])
    with pytest.raises(JetxError, match="dot failed to render the tree: Error: .*16384"):
        render_tree(tree, tmp_path / "t.svg")
    assert capfd.readouterr().err == ""  # dot's own messages are in the error, not on stderr
    assert not (tmp_path / "t.svg").exists()
