"""One escaping rule per output medium, for every name that comes from a file or a store.

Run folder names, config values, feature names, annotator names and leaf labels are user data: any of
them may hold markup, control characters or bytes that are not UTF-8. Whatever shows such a name passes
it through the function of the medium it lands in, and through no other:

* `html_text` / `html_attr`: HTML pages (reports, the proxies' pages);
* `markdown`: viser's GUI markdown, which renders HTML as well as markdown;
* `code_block`: text shown verbatim in a markdown code block (stories);
* `code_span`: one line shown verbatim in a markdown inline code span;
* `dot`: Graphviz DOT double-quoted strings;
* `acmi`: Tacview ACMI property values;
* `plotly`: plotly figure text (titles, axis titles, legend names, annotations, hover texts and templates);
* `rerun_path_part`: one part of a Rerun entity path;
* `terminal`: text printed to a terminal or a log line.

Each function takes any `str` (lone surrogates included, as `os.fsdecode` makes of non-UTF-8 bytes) and
returns text that is valid UTF-8 and shows the name literally in that medium.
"""

from __future__ import annotations

import html
import re
import unicodedata

# ASCII punctuation: CommonMark lets a backslash escape exactly these characters.
_MD_PUNCT = frozenset("!\"#$%&'()*+,-./:;<=>?@[\\]^_`{|}~")
_SURROGATE = re.compile("[\ud800-\udfff]")


def printable(text: str, newlines: bool = False) -> str:
    """`text` with lone surrogates and control characters (C0, DEL, C1, line/paragraph separators)
    written as visible escapes (``\\x1b``, ``\\udcff``), so it prints as one line in any medium
    (keeping ``\\n`` line breaks if `newlines`)."""
    text = _SURROGATE.sub(lambda m: f"\\u{ord(m.group()):04x}", text)
    out = []
    for ch in text:
        if newlines and ch == "\n":
            out.append(ch)
            continue
        cat = unicodedata.category(ch)
        if cat in ("Cc", "Zl", "Zp") or cat == "Cf" and ch in "\u202a\u202b\u202c\u202d\u202e\u2066\u2067\u2068\u2069":
            # Control characters and bidirectional overrides can rewrite what a reader sees.
            out.append(f"\\x{ord(ch):02x}" if ord(ch) < 0x100 else f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return "".join(out)


def terminal(text: str, newlines: bool = False) -> str:
    """Text for a terminal or a log file: no escape sequences, valid UTF-8, one line unless `newlines`."""
    return printable(text, newlines)


def html_text(text: str, newlines: bool = False) -> str:
    """Text placed between HTML tags (element content): shown literally, never parsed as markup
    (line breaks kept if `newlines`, for `<pre>` blocks)."""
    return html.escape(printable(text, newlines), quote=True)


def html_attr(text: str) -> str:
    """Text placed in a double-quoted HTML attribute value."""
    return html.escape(printable(text), quote=True)


def markdown(text: str) -> str:
    """Text placed in viser GUI markdown, shown literally.

    viser's markdown renders raw HTML, so `<`, `>` and `&` become character references (which markdown
    turns back into literal text) and every other ASCII punctuation character is backslash-escaped, so
    no emphasis, link, table cell, heading or code span can start inside a name.
    """
    out = []
    for ch in printable(text):
        if ch == "<":
            out.append("&lt;")
        elif ch == ">":
            out.append("&gt;")
        elif ch == "&":
            out.append("&amp;")
        elif ch in _MD_PUNCT:
            out.append("\\" + ch)
        else:
            out.append(ch)
    return "".join(out)


def code_block(text: str) -> str:
    """Multi-line text for the inside of a fenced (```) markdown code block, shown verbatim.

    A code block shows its content literally, so only what could close the fence matters: backticks
    become the look-alike U+02CB, and control characters are made visible line by line.
    """
    return printable(text, newlines=True).replace("`", "\u02cb")


def code_span(text: str) -> str:
    """One line for the inside of a single-backtick markdown code span, shown verbatim.

    Inside a code span nothing is markup, so only a backtick (which would close it) and line breaks
    (a blank line would end the paragraph) matter: backticks become the look-alike U+02CB and control
    characters are made visible.
    """
    return printable(text).replace("`", "\u02cb")


def dot(text: str) -> str:
    """Text for the inside of a Graphviz DOT double-quoted string (a label or an id).

    Backslashes are doubled (DOT reads `\\N`, `\\l`, ... as escapes) and quotes escaped; newlines and
    other control characters are made visible so a label stays one line.
    """
    return printable(text).replace("\\", "\\\\").replace('"', '\\"')


def acmi(text: str) -> str:
    """Text for a Tacview ACMI property value: commas and backslashes escaped, one line."""
    return printable(text).replace("\\", "\\\\").replace(",", "\\,")


def plotly(text: str) -> str:
    """Text for a plotly figure: titles, axis titles, legend names, annotations, hover texts and the
    literal parts of hover templates.

    plotly.js turns `<b>`, `<a href>`, `<span style>`, `<br>`, ... into SVG elements, decodes `&...;`
    character references, substitutes `%{...}` in templates and hands `$...$` to MathJax: so `&`, `<`,
    `>`, `%` and `$` become numeric character references, which plotly shows as the characters.
    """
    refs = {"&": "&amp;", "<": "&lt;", ">": "&gt;", "%": "&#37;", "$": "&#36;"}
    return "".join(refs.get(ch, ch) for ch in printable(text))


def rerun_path_part(text: str) -> str:
    """One part of a Rerun entity path (between slashes), by Rerun's own escaping: a name with `/`,
    spaces or other special characters stays one part and reads back as itself."""
    import rerun as rr  # optional dependency: only the Rerun export calls this

    return rr.escape_entity_path_part(printable(text))
