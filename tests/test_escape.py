"""Each medium's escaping shows hostile names literally: parsed back by the medium's own parser."""

from __future__ import annotations

import html
import json
import re
import subprocess
import unicodedata

import pytest
from markdown_it import MarkdownIt

from jetx import escape

HOSTILE = [
    "<iframe srcdoc=\"<script>parent.alert(1)</script>\"></iframe>",
    "<img src=x onerror=alert(1)>",
    "**bold** _it_ `code` [link](javascript:alert(1)) ![i](x)",
    "a | b | c\n| --- |\n",
    "\n```\n<script>alert(1)</script>\n```\n",
    "# heading\n> quote\n- item",
    "&lt;script&gt; &amp; &#60;b&#62;",
    "\x1b[31mred\x1b[0m\x07\r\x00",
    "caf\u00e9 \u202eevil\u202c \udcff\udc80",
    "back\\slash \\N \\l \"quoted\" comma,comma",
    "alt",
    "",
]


def _no_tags(rendered: str, allowed: tuple[str, ...]) -> str:
    for tag in allowed:
        rendered = rendered.replace(tag, "")
    assert "<" not in rendered and ">" not in rendered, rendered
    return rendered


@pytest.mark.parametrize("name", HOSTILE)
def test_markdown_shows_the_name_as_one_literal_paragraph(name):
    rendered = MarkdownIt("commonmark", {"html": True}).render(escape.markdown(name)).strip()
    if not name:
        assert rendered == ""
        return
    inner = _no_tags(rendered, ("<p>", "</p>"))
    assert rendered.startswith("<p>") and rendered.count("<p>") == 1
    assert html.unescape(inner) == escape.printable(name)


@pytest.mark.parametrize("name", HOSTILE)
def test_code_block_cannot_be_closed_from_inside(name):
    rendered = MarkdownIt("commonmark", {"html": True}).render("```\n" + escape.code_block(name) + "\n```\n")
    assert rendered.count("<pre><code>") == 1
    inner = _no_tags(rendered, ("<pre><code>", "</code></pre>")).rstrip("\n")
    assert html.unescape(inner) == escape.printable(name, newlines=True).replace("`", "\u02cb").rstrip("\n")


@pytest.mark.parametrize("name", HOSTILE)
def test_html_text_is_never_markup(name):
    out = escape.html_text(name)
    assert "<" not in out and ">" not in out and '"' not in out
    assert html.unescape(out) == escape.printable(name)
    assert "\n" not in out and "\n" in escape.html_text("a\nb", newlines=True)


@pytest.mark.parametrize("name", HOSTILE)
def test_terminal_text_has_no_control_characters_and_is_utf8(name):
    out = escape.terminal(name)
    assert not any(unicodedata.category(ch) in ("Cc", "Cs") for ch in out)
    assert "\u202e" not in out
    out.encode("utf-8")  # strict: no lone surrogates left


@pytest.mark.parametrize("name", [n for n in HOSTILE if n])
def test_dot_label_reads_back_literally(name):
    source = f'digraph {{ n [label="{escape.dot(name)}"] }}'
    out = subprocess.run(["dot", "-Tjson"], input=source, capture_output=True, text=True, check=True).stdout
    label = json.loads(out)["objects"][0]["label"]
    assert label.replace("\\\\", "\\").replace('\\"', '"') == escape.printable(name)


@pytest.mark.parametrize("name", HOSTILE)
def test_acmi_value_splits_back_into_one_field(name):
    value = escape.acmi(name)
    fields, cur, i = [], "", 0
    while i < len(value):  # the ACMI reader's rule: backslash escapes the next character
        if value[i] == "\\":
            cur += value[i + 1]
            i += 2
        elif value[i] == ",":
            fields.append(cur)
            cur, i = "", i + 1
        else:
            cur += value[i]
            i += 1
    fields.append(cur)
    assert fields == [escape.printable(name)]
    assert "\n" not in value


@pytest.mark.parametrize("name", HOSTILE)
def test_code_span_is_one_literal_span(name):
    rendered = MarkdownIt("commonmark", {"html": True}).render("x `" + escape.code_span(name) + "` y").strip()
    if not name.strip():
        return  # an empty or blank span is not a code span in CommonMark
    assert rendered.count("<code>") == 1 and rendered.startswith("<p>x <code>") and rendered.endswith("</code> y</p>")
    inner = rendered[len("<p>x <code>"):-len("</code> y</p>")]
    assert "<" not in inner and ">" not in inner
    assert html.unescape(inner) == escape.printable(name).replace("`", "\u02cb").strip(" ")


# plotly.js's text rule (src/lib/svg_text_utils.js): split at <...>, known tags become SVG elements, then
# character references are decoded with this table; templates substitute %{...}; $...$ goes to MathJax.
_PLOTLY_SPLIT = re.compile(r"(<[^<>]*>)")
_PLOTLY_ENTITIES = {"mu": "\u03bc", "amp": "&", "lt": "<", "gt": ">", "nbsp": "\u00a0", "times": "\u00d7",
                    "plusmn": "\u00b1", "deg": "\u00b0"}


def _plotly_decode(text: str) -> str:
    def ref(m: re.Match) -> str:
        r = m.group(1)
        if r.startswith("#"):
            return chr(int(r[2:], 16) if r[1] == "x" else int(r[1:]))
        return _PLOTLY_ENTITIES.get(r, m.group(0))

    return re.sub(r"&(#\d+|#x[\da-fA-F]+|[a-z]+);", ref, text)


@pytest.mark.parametrize("name", HOSTILE + ["%{x} %{customdata[0]} $\\alpha$ <extra>x</extra>"])
def test_plotly_text_has_no_tags_templates_or_math(name):
    out = escape.plotly(name)
    assert len(_PLOTLY_SPLIT.split(out)) == 1  # no tag at all
    assert "%{" not in out and "$" not in out
    assert _plotly_decode(out) == escape.printable(name)


def _path_parts(path: str) -> int:
    """How many parts an entity path has: slashes not escaped by a backslash, plus one."""
    parts, i = 1, 1 if path.startswith("/") else 0
    while i < len(path):
        if path[i] == "\\":
            i += 2
            continue
        parts += path[i] == "/"
        i += 1
    return parts


@pytest.mark.parametrize("name", [n for n in HOSTILE if n] + ["a/b/c", "  spaces  ", "traj/1/../2"])
def test_rerun_path_part_reads_back_as_one_part(name, tmp_path):
    rr = pytest.importorskip("rerun")
    from rerun.chunk import RrdReader

    path = "traj/7/features/" + escape.rerun_path_part(name)
    rec = rr.RecordingStream("jetx-test")
    rec.save(str(tmp_path / "a.rrd"))
    rec.log(path, rr.Scalars(1.0))
    rec.flush()
    rec.disconnect()
    logged = [c.entity_path for c in RrdReader(tmp_path / "a.rrd").stream() if "features" in c.entity_path]
    assert logged == ["/" + path]  # Rerun parsed the path and wrote it back unchanged
    assert _path_parts(logged[0]) == 4
