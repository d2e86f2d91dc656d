"""Every colour jetx draws with, and threshold rounding.

* The diverging reward scale (`RewardScale`) shared by tree diagrams and plots: one scale maps a leaf
  reward to a colour so that a leaf looks the same in the Graphviz diagram, the partition plot and the
  predicted-vs-oracle plot of one report: red is low reward, blue is high.
* One fixed colour per leaf number (`leaf_color`) for the 3D views: the web viewer, the labelling app,
  the Rerun recording and their legends. It depends on the leaf number only, so it does not change when
  a filter hides some trajectories.
* The paper's red-blue scale for trajectory returns (`return_colors`).
"""

from __future__ import annotations

import colorsys
import math
from dataclasses import dataclass
from typing import Any, Iterable, Sequence

import numpy as np
from plotly.colors import sample_colorscale

# Red (low) to blue (high) through near-white, as in the paper's figures.
REWARD_COLORSCALE = "RdBu"
# Regret is the other way round: blue (no regret) to red (worse than random).
REGRET_COLORSCALE = "RdBu_r"


@dataclass(frozen=True)
class RewardScale:
    """A diverging map from reward to [0, 1] (then to a colour).

    The centre (white) is 0 when the rewards straddle 0, so sign reads directly; otherwise it is the
    middle of the range, because fitted trees often give rewards of one sign only (the return estimates
    are shifted to be non-negative, or non-positive for Land) and centring at 0 would paint every leaf
    in one hue.
    """

    low: float
    high: float
    centre: float

    @classmethod
    def from_values(cls, values: Iterable[float]) -> "RewardScale":
        """The scale spanning `values`.

        Values within a billionth of the largest magnitude of 0 count as 0 (a fit's round-off, such as
        2.4e-15, is not a reward). When every value is the same (a one-leaf constant tree), the scale is
        symmetric about 0 through it (-1..+1 when it is 0), so the legend reads round numbers and the
        colour says the sign.
        """
        arr = np.asarray(list(values), dtype=np.float64)
        arr = arr[np.isfinite(arr)]
        if arr.size == 0:
            return cls(-1.0, 1.0, 0.0)
        tiny = 1e-9 * max(1.0, float(np.max(np.abs(arr))))
        arr = np.where(np.abs(arr) <= tiny, 0.0, arr)
        lo, hi = float(arr.min()), float(arr.max())
        if hi - lo <= tiny:
            half = abs(lo) if lo != 0.0 else 1.0
            return cls(-half, half, 0.0)
        centre = 0.0 if lo < 0.0 < hi else 0.5 * (lo + hi)
        return cls(lo, hi, centre)

    @classmethod
    def of_tree(cls, tree: Any, rewards: Iterable[float] = ()) -> "RewardScale":
        """The scale of a tree: every reward its leaves can give (a linear leaf's whole range, not only
        its mean) and the step rewards `rewards` (e.g. its predictions on the data), so a linear leaf's
        steps are never off the scale."""
        values = [v for leaf in tree.leaves() for v in tree.leaf_reward_range(leaf)]
        return cls.from_values([*values, *np.asarray(list(rewards), dtype=np.float64).tolist()])

    @property
    def half_width(self) -> float:
        """Distance from the centre to the farther end of the range."""
        return max(self.high - self.centre, self.centre - self.low, 1e-12)

    def position(self, value: float) -> float:
        """Where `value` sits on the colour scale, in [0, 1] (0.5 = centre)."""
        t = 0.5 + 0.5 * (float(value) - self.centre) / self.half_width
        return min(1.0, max(0.0, t))

    def rgb(self, value: float) -> tuple[int, int, int]:
        """The colour of `value` as 0..255 integers."""
        return _parse_rgb(sample_colorscale(REWARD_COLORSCALE, [self.position(value)])[0])

    def hex(self, value: float) -> str:
        """The colour of `value` as '#rrggbb' (what Graphviz wants)."""
        return "#%02x%02x%02x" % self.rgb(value)

    def css(self, value: float, alpha: float = 1.0) -> str:
        """The colour of `value` as a CSS rgba() string (what plotly wants)."""
        r, g, b = self.rgb(value)
        return f"rgba({r}, {g}, {b}, {alpha:g})"

    def text_colour(self, value: float) -> str:
        """Black or white, whichever reads better on the fill of `value`."""
        r, g, b = self.rgb(value)
        luminance = 0.2126 * r + 0.7152 * g + 0.0722 * b
        return "#000000" if luminance > 140 else "#ffffff"

    def plotly_colorscale(self) -> list[list]:
        """A plotly colorscale over [low, high] that agrees with `position` (for colour bars)."""
        lo, hi = self.position(self.low), self.position(self.high)
        stops = np.linspace(0.0, 1.0, 11)
        colours = sample_colorscale(REWARD_COLORSCALE, list(lo + stops * (hi - lo)))
        return [[float(s), c] for s, c in zip(stops, colours)]

    def ticks(self, n: int = 5) -> list[float]:
        """About `n` round values from low to high for a legend or colour bar (steps of 1, 2 or 5 times a
        power of ten; 0 among them whenever the range straddles it)."""
        span = self.high - self.low
        if not span > 0:
            return [self.low]
        power = 10.0 ** math.floor(math.log10(span / max(n - 1, 1)))
        best: list[float] = []
        for step in (m * p for p in (power / 10, power, power * 10) for m in (1.0, 2.0, 5.0)):
            first = math.ceil(self.low / step - 1e-9) * step
            vals = [first + k * step for k in range(int((self.high - first) / step + 1e-9) + 1)]
            if len(vals) >= 3 and (not best or abs(len(vals) - n) < abs(len(best) - n)):
                best = vals
        step = best[1] - best[0] if len(best) > 1 else 1.0
        return [0.0 if abs(v) < 1e-9 * step else float(f"{v:.12g}") for v in best] or [self.low, self.high]

    def colorbar(self, title: str = "reward") -> dict[str, Any]:
        """A plotly colour bar of this scale with round ticks."""
        ticks = self.ticks()
        return dict(title=dict(text=title, side="right"), thickness=12, len=0.7, tickvals=ticks,
                    ticktext=[reward_text(v) for v in ticks])


def _parse_rgb(text: str) -> tuple[int, int, int]:
    # plotly returns 'rgb(r, g, b)' with possibly fractional components
    inner = text[text.index("(") + 1 : text.index(")")]
    r, g, b = (int(round(float(v))) for v in inner.split(",")[:3])
    return r, g, b


def format_number(value: float, digits: int = 3) -> str:
    """A number rounded to `digits` significant digits for display, never in exponent form above 1.

    Integers with more digits than `digits` keep all of them (12346, not 1.23e+04); tiny values keep
    their significant digits (0.000123).
    """
    v = float(value)
    if not math.isfinite(v):
        return str(v)
    if v == 0.0:
        return "0"
    if abs(v) >= 10.0**digits:
        return str(int(round(v)))
    if abs(v) < 1e-4:
        return f"{v:.{digits}g}"
    return np.format_float_positional(v, precision=digits, unique=True, fractional=False, trim="-")


def threshold_labels(thresholds: Sequence[float], min_digits: int = 3, max_digits: int = 8) -> list[str]:
    """Display strings for the thresholds of one feature, distinct wherever the values are distinct.

    Three significant digits read well ('43.3', '0.05'); when two different thresholds on the same
    feature would print alike, both get more digits until they differ, so a diagram never shows two
    rules that look identical but are not.
    """
    values = [float(t) for t in thresholds]
    distinct = sorted(set(values))
    for digits in range(min_digits, max_digits + 1):
        labels = {v: format_number(v, digits) for v in distinct}
        if len(set(labels.values())) == len(distinct):
            break
    return [labels[v] for v in values]


def reward_text(value: float) -> str:
    """A reward for labels: three significant digits with an explicit sign ('+3.12', '-0.05')."""
    text = format_number(value, 3)
    return text if text.startswith("-") or text == "0" else "+" + text


def leaf_reward_text(tree: Any, leaf: int) -> str:
    """A leaf's reward for labels: reward_text of a constant leaf, '2.1 - 0.03 x dist' of a linear one."""
    return tree.leaf_formula(leaf, 3) if tree.is_linear(leaf) else reward_text(tree.leaf_reward(leaf))


def leaf_clip_text(tree: Any, leaf: int) -> str | None:
    """'dist 20..80, alt 50..90': the ranges a linear leaf's features are fitted on and clipped to; None
    for a constant leaf."""
    clips = tree.leaf_clips(leaf)
    if not clips:
        return None
    return ", ".join(f"{name} {format_number(lo, 3)}..{format_number(hi, 3)}" for name, lo, hi in clips)


def leaves_text(n: int) -> str:
    """'1 leaf', '6 leaves'."""
    return f"{n} leaf" if n == 1 else f"{n} leaves"


# A 20-colour qualitative palette (Tableau 20 order: strong colours first, then their light partners),
# so trees of up to 10 leaves get clearly distinct colours; more leaves continue on golden-ratio hues.
_BASE = np.array(
    [
        (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
        (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207),
        (174, 199, 232), (255, 187, 120), (152, 223, 138), (255, 152, 150), (197, 176, 213),
        (196, 156, 148), (247, 182, 210), (199, 199, 199), (219, 219, 141), (158, 218, 229),
    ],
    dtype=np.uint8,
)
UNKNOWN_LEAF_RGB = (90, 90, 90)  # timesteps whose leaf is not known (no tree, no stored leaf ids)


def leaf_color(leaf: int) -> tuple[int, int, int]:
    """RGB 0-255 of leaf number `leaf` (1-based); leaf 0 or less means unknown (dark grey)."""
    leaf = int(leaf)
    if leaf <= 0:
        return UNKNOWN_LEAF_RGB
    if leaf <= len(_BASE):
        r, g, b = _BASE[leaf - 1]
        return int(r), int(g), int(b)
    hue = (0.13 + 0.618033988749895 * leaf) % 1.0
    r, g, b = colorsys.hsv_to_rgb(hue, 0.75, 0.85)
    return int(r * 255), int(g * 255), int(b * 255)


def leaf_colors(leaves: np.ndarray) -> np.ndarray:
    """uint8 RGB [..., 3] for an integer array of leaf numbers."""
    leaves = np.asarray(leaves, dtype=np.int64)
    uniq = np.unique(leaves)
    table = {int(v): leaf_color(int(v)) for v in uniq}
    out = np.zeros(leaves.shape + (3,), dtype=np.uint8)
    for v, rgb in table.items():
        out[leaves == v] = rgb
    return out


def return_colors(values: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """uint8 RGB [..., 3] on a red (low, poor) -> light grey -> blue (high, good) scale over [lo, hi].

    The paper colours trajectories "on a red-blue scale according to its ORR"; a diverging scale through
    a light neutral keeps mid values readable on the white background.
    """
    values = np.asarray(values, dtype=np.float64)
    span = hi - lo if np.isfinite(hi - lo) and hi > lo else 1.0
    s = np.clip((values - lo) / span, 0.0, 1.0)[..., None]
    red = np.array([202, 0, 32], dtype=np.float64)
    mid = np.array([190, 190, 190], dtype=np.float64)
    blue = np.array([5, 113, 176], dtype=np.float64)
    lower = red + (mid - red) * (s / 0.5)
    upper = mid + (blue - mid) * ((s - 0.5) / 0.5)
    rgb = np.where(s < 0.5, lower, upper)
    rgb = np.where(np.isfinite(values)[..., None], rgb, np.array(UNKNOWN_LEAF_RGB, dtype=np.float64))
    return np.clip(np.rint(rgb), 0, 255).astype(np.uint8)


def hex_color(rgb: tuple[int, int, int]) -> str:
    """'#1f77b4' for an RGB tuple."""
    return "#{:02x}{:02x}{:02x}".format(*(int(c) for c in rgb))
