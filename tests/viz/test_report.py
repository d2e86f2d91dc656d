"""`jetx report`: the HTML file's content, bad input, and rendering in a real headless Chromium."""

from __future__ import annotations

import re
import shutil
from pathlib import Path
from urllib.parse import unquote

import numpy as np
import pytest

from jetx.cli import main
from jetx.viz.report import SECTIONS, build_report
from viz_runs import make_run

ARTIFACTS = Path(__file__).resolve().parents[2] / "test-artifacts"
CHROMIUM = next((p for p in ("/usr/bin/chromium", "/usr/bin/chromium-browser") if Path(p).exists()),
                shutil.which("chromium"))
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--no-first-run", "--disable-sync"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("report")
    return [make_run(base / f"chase-tree-{s}", seed=s) for s in range(3)]


@pytest.fixture(scope="module")
def report(runs, tmp_path_factory):
    out = tmp_path_factory.mktemp("out") / "chase.html"
    build_report(runs, out, traj=[3, 10], features="dist,alt")
    return out


def test_report_is_one_self_contained_file(report):
    text = report.read_text()
    for sid, title in SECTIONS:
        assert f'<section id="{sid}">' in text and f"<h2>{title}</h2>" in text
    # plotly.js embedded exactly once, nothing loaded from anywhere
    assert len(re.findall(r"plotly\.js v\d", text)) == 1
    assert not re.search(r"<script[^>]+src=", text) and not re.search(r"<link[^>]+href=", text)
    assert text.count("Plotly.newPlot(") == 6  # learning, rewards, trajectories, partition, 2 stories
    # the diagrams are inline SVG naming every leaf
    assert '<div class="diagram" id="diagram-full"><svg' in text
    for leaf in range(1, 7):
        assert f">leaf {leaf}<" in text
    # the stories come from jetx.explain's nested program
    assert 'id="story-3"' in text and 'id="story-10"' in text and "if alt &gt;= 50:" in text
    assert "chase-tree-0" in text and "versions recorded with the run" in text and "numpy" in text


def test_report_picks_a_trajectory_when_none_is_chosen(runs, tmp_path):
    out = build_report(runs[0], tmp_path / "r.html")
    text = out.read_text()
    assert "No trajectories chosen" in text and text.count('class="story"') == 1


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--update", "40"], "update 40 does not exist in {run}: valid updates are 1..30"),
        (["--features", "dist,wobble"], "unknown feature wobble"),
        (["--features", "dist"], "needs exactly two features, got 1"),
        (["--series", "alt,wobble"], "unknown feature wobble"),
        (["--traj", "77"], "trajectory 77 does not exist"),
        (["--out", "{tmp}/nowhere/r.html"], "{tmp}/nowhere': no such folder to write 'r.html'"),
        (["--out", "{tmp}/r.svg"], "a report is an HTML file"),
        (["--window", "0"], "'--window': Input should be greater than or equal to 1 (valid: 1..100000)"),
    ],
)
def test_report_bad_input_is_one_line_and_exit_2(runs, tmp_path, capsys, extra, message):
    extra = [a.format(tmp=tmp_path) for a in extra]
    if "--out" not in extra:
        extra += ["--out", str(tmp_path / "r.html")]
    with pytest.raises(SystemExit) as exc:
        main(["report", str(runs[0]), *extra])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ") and message.format(tmp=tmp_path, run=runs[0]) in err
    assert not list(tmp_path.glob("r.*"))


def test_report_of_a_run_without_updates_or_a_tree_json(tmp_path, capsys):
    fresh = make_run(tmp_path / "fresh", n_traj=3, updates=False)
    (tmp_path / "t.json").write_text("{}")
    for src, message in ((fresh, "no reward-model updates yet"), (tmp_path / "t.json", "needs a run folder")):
        with pytest.raises(SystemExit) as exc:
            main(["report", str(src), "--out", str(tmp_path / "r.html")])
        assert exc.value.code == 2 and message in capsys.readouterr().err


@pytest.mark.browser
@pytest.mark.skipif(CHROMIUM is None, reason="Chromium is not installed (apt-get install chromium)")
def test_report_renders_in_headless_chromium(report):
    playwright = pytest.importorskip("playwright.sync_api",
                                     reason="playwright is not installed (pip install playwright)")
    ARTIFACTS.mkdir(exist_ok=True)
    errors: list[str] = []
    requests: list[str] = []
    with playwright.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 1000})
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.on("requestfailed", lambda r: errors.append(f"failed request {r.url}"))
            page.on("request", lambda r: requests.append(r.url))
            page.goto(report.as_uri(), wait_until="load")
            # every figure drawn: plotly adds .main-svg layers inside each .js-plotly-plot
            page.wait_for_function(
                "[...document.querySelectorAll('.plotly-graph-div')].every(d => d.querySelector('.main-svg'))",
                timeout=45000,
            )
            for sid, _ in SECTIONS:
                box = page.locator(f"section#{sid}").bounding_box()
                assert box is not None and box["height"] > 60, sid
            plots = page.locator(".js-plotly-plot")
            assert plots.count() == 6
            for i in range(plots.count()):
                plot = plots.nth(i)
                assert plot.locator(".main-svg").count() >= 1
                assert plot.bounding_box()["height"] > 200
            # data reached the page: lines in the learning curves, markers in the reward scatter
            assert page.locator("#plot-learning .scatterlayer .trace").count() >= 5
            # every timestep of the first run is a marker
            assert page.locator("#plot-rewards .scatterlayer .point").count() == 30 * 20
            assert page.locator("#plot-partition .scatterlayer .trace").count() >= 4
            # the inline Graphviz diagrams are visible and name every leaf
            full = page.locator("#diagram-full svg")
            assert full.bounding_box()["width"] > 300
            texts = full.locator("text").all_text_contents()
            assert {f"leaf {i}" for i in range(1, 7)} <= set(texts)
            assert page.locator("#diagram-subtree svg text", has_text="leaf 3").count() == 1
            assert page.locator("pre.program").count() == 2
            page.screenshot(path=str(ARTIFACTS / "report.png"), full_page=True)
            page.locator("section#partition").screenshot(path=str(ARTIFACTS / "report-partition.png"))
        finally:
            browser.close()
    assert errors == [], errors
    assert [unquote(u) for u in requests] == [unquote(report.as_uri())], requests
    assert (ARTIFACTS / "report.png").stat().st_size > 10000


def test_rewards_caption_fits_the_kind_of_leaves():
    from jetx.trainer.reward.tree import LinearLeaves, RewardTree
    from jetx.viz.report import _rewards_caption

    one = RewardTree.single_leaf(["a", "b"], 0.0)
    assert "single constant leaf" in _rewards_caption(one)
    lin = LinearLeaves(np.array([[1]]), np.array([[0.5]]), np.array([[0.0]]), np.array([[-1.0]]), np.array([[1.0]]))
    linear = RewardTree(["a", "b"], [-1], [np.nan], [-1], [-1], [0.0], linear=lin)
    text = _rewards_caption(linear)
    assert "linear leaf" in text and "spread up and down" in text and "coloured by the reward" in text
    two = RewardTree(["a", "b"], [0, -1, -1], [0.5, np.nan, np.nan], [1, -1, -1], [2, -1, -1], [0.0, -1.0, 1.0])
    assert "linear" not in _rewards_caption(two) and "horizontal line" in _rewards_caption(two)
