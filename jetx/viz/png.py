"""Plotly figures as PNG images, for documents that cannot embed interactive HTML.

With kaleido installed, plotly's own `write_image` is used. Otherwise the figure is rendered by the
headless Chromium that jetx's reports already rely on (Debian's ``chromium``, installed by
scripts/install.sh): a static page with plotly.js inline, screenshotted at the figure's size. No network
access is needed either way.
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from pathlib import Path

import plotly.graph_objects as go
import plotly.io as pio

from jetx.errors import JetxError
from jetx.fs import atomic_output

_CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "chrome")


def chromium_path() -> str | None:
    """The Chromium (or Chrome) executable on PATH, or None."""
    return next((p for p in map(shutil.which, _CHROMIUM_NAMES) if p), None)


def png_available() -> bool:
    """Whether `write_png` can work here (kaleido or a Chromium)."""
    try:
        import kaleido  # noqa: F401
    except ImportError:
        return chromium_path() is not None
    return True


def write_png(fig: go.Figure, path: str | Path, width: int = 1400, height: int | None = None) -> Path:
    """Write `fig` as a PNG of `width` x `height` CSS pixels (height: the figure's, else 500).

    Raises:
        JetxError: neither kaleido nor Chromium is available, or rendering failed.
    """
    path = Path(path)
    height = int(height or fig.layout.height or 500)
    fig = go.Figure(fig).update_layout(width=width, height=height)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        import kaleido  # noqa: F401
    except ImportError:
        kaleido = None
    exe = None if kaleido is not None else chromium_path()
    if kaleido is None and exe is None:
        raise JetxError(f"{path}: PNG figures need kaleido (pip install kaleido) or Chromium (apt-get install chromium)")
    with atomic_output(path) as out:  # written beside `path`, renamed into place once complete
        if kaleido is not None:
            fig.write_image(str(out), format="png", width=width, height=height)
        else:
            _chromium_png(fig, exe, out, width, height, path)
    return path


def _chromium_png(fig: go.Figure, exe: str, out: Path, width: int, height: int, shown: Path) -> None:
    """Screenshot `fig` with headless Chromium into the file `out`; JetxError naming `shown` if it fails."""
    page = pio.to_html(fig, full_html=True, include_plotlyjs=True, config={"staticPlot": True})
    page = page.replace("<head>", "<head><style>html, body { margin: 0; padding: 0; overflow: hidden; }</style>", 1)
    with tempfile.TemporaryDirectory(prefix="jetx-png-") as tmp:
        html = Path(tmp) / "figure.html"
        html.write_text(page, encoding="utf-8")
        shot = Path(tmp) / "figure.png"  # Chromium picks the image type by the suffix: shoot here, copy to `out`
        cmd = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", "--mute-audio",
               f"--user-data-dir={Path(tmp) / 'profile'}", f"--window-size={width},{height}",
               "--virtual-time-budget=20000", f"--screenshot={shot}", html.as_uri()]
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
        except (OSError, subprocess.TimeoutExpired) as exc:
            raise JetxError(f"{shown}: Chromium could not render the figure ({type(exc).__name__})") from None
        if proc.returncode == 0 and shot.is_file() and shot.stat().st_size > 0:
            shutil.copyfile(shot, out)
            return
        tail = (proc.stderr or "").strip().splitlines()[-1:] or [f"exit code {proc.returncode}"]
        raise JetxError(f"{shown}: Chromium could not render the figure ({tail[0][:200]})")
