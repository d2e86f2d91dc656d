"""What the labelling page shows of one pair: two flights, **A** (blue) and **B** (orange), in one 3D scene
(side by side or overlaid, over `jetx view`'s ground and jet meshes) and a strip of altitude, distance to the
reference jet and g over time for both.

The pure pieces (`traj_view`, `strip_series`, `strip_data`, `strip_scales`, `pair_layout`, `pair_camera`)
are tested without a browser; `PairScene` draws them into a viser server. Nothing here names a
trajectory's return or the reward tree's opinion: a label should reflect the flights only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from jetx import escape
from jetx.trainer.flight.trajectory import Trajectory
from jetx.viz.scene.ground import add_ground
from jetx.viz.scene.mesh import jet_mesh
from jetx.viz.scene.paths import (
    RJ_SAMPLES_PER_STEP,
    SCENE_UNIT_M,
    SELECTED_SAMPLES_PER_STEP,
    Extent,
    extent,
    segments,
    to_scene,
    top_camera,
)
from jetx.viz.scene.playback import JET_SIZE, Pose
from jetx.viz.scene.run_view import TrajView
from jetx.label.queue import Pair

A_RGB = (30, 90, 200)
B_RGB = (225, 115, 15)
A_RJ_RGB = (120, 150, 205)
B_RJ_RGB = (215, 170, 125)
SIDES = (("a", A_RGB, A_RJ_RGB), ("b", B_RGB, B_RJ_RGB))
LAYOUTS = ("Side by side", "Overlaid")
CAMERAS = ("Overview", "Top", "Chase A", "Chase B", "Free")
STRIP = (("alt", "altitude", "m"), ("dist", "distance to RJ", "m"), ("g", "g load", "g"))


def traj_view(tr: Trajectory, traj_id: int) -> TrajView:
    """A trajectory as the 3D pieces of `jetx view` take it (no tree: labellers see flights only)."""
    T = tr.length
    return TrajView(id=int(traj_id), episode=tr.info.get("episode"), task=tr.task,
                    states=np.asarray(tr.states, dtype=np.float64),
                    features=np.asarray(tr.features, dtype=np.float64).reshape(T, -1),
                    oracle_rewards=np.asarray(tr.oracle_rewards, dtype=np.float64),
                    leaves=np.zeros(T, np.int64), predicted=np.full(T, np.nan), end_reason=tr.end_reason)


def strip_series(view: TrajView) -> dict[str, np.ndarray]:
    """Key quantities at the state times 0..T: altitude (m), EJ-RJ distance (m), g load.

    Altitude and distance come from the states, so they match the playback exactly; g is the g_force
    feature of each transition, shown at the transition's end (and its first value at t = 0).
    """
    from jetx.trainer.flight.features import FEATURE_INDEX
    from jetx.trainer.flight.state import EJ_POS, RJ_POS

    s = view.states
    alt = s[:, EJ_POS][:, 2]
    dist = np.linalg.norm(s[:, EJ_POS] - s[:, RJ_POS], axis=1)
    gf = view.features[:, FEATURE_INDEX["g_force"]] if view.length else np.zeros(0)
    g = np.concatenate([gf[:1], gf]) if view.length else np.full(len(s), np.nan)
    return {"alt": alt, "dist": dist, "g": g}


def strip_data(sa: dict[str, np.ndarray], sb: dict[str, np.ndarray], t: float) -> dict[str, tuple[np.ndarray, ...]]:
    """uPlot data per quantity: (time, A, B, A now, B now) on whole seconds plus the playback time t.

    A flight that has ended has NaN there (no line); the "now" series are NaN except at t, where they
    mark each flight's current value.
    """
    n_a, n_b = len(sa["alt"]), len(sb["alt"])
    t_max = max(n_a, n_b) - 1
    t = float(np.clip(t, 0.0, t_max))
    x = np.union1d(np.arange(t_max + 1, dtype=np.float64), [t])
    k = int(np.searchsorted(x, t))
    out = {}
    for key in sa:
        cols = []
        for s in (sa[key], sb[key]):
            grid = np.arange(len(s), dtype=np.float64)
            y = np.interp(x, grid, s)
            y[x > grid[-1] + 1e-9] = np.nan
            cols.append(y)
        now = [np.full(len(x), np.nan), np.full(len(x), np.nan)]
        for c, col in enumerate(cols):
            now[c][k] = col[k]
        out[key] = (x, cols[0], cols[1], now[0], now[1])
    return out


def strip_scales(ya: np.ndarray, yb: np.ndarray, t_max: float) -> dict[str, dict[str, Any]]:
    """uPlot scales of one strip chart: x = 0..t_max seconds (not dates), y = the values' range + 5 %."""
    vals = np.concatenate([ya, yb])
    vals = vals[np.isfinite(vals)]
    lo, hi = (float(vals.min()), float(vals.max())) if len(vals) else (0.0, 1.0)
    pad = 0.05 * (hi - lo) if hi > lo else max(1.0, 0.05 * abs(hi))
    return {"x": {"time": False, "range": (0.0, float(max(t_max, 1.0)))}, "y": {"range": (lo - pad, hi + pad)}}


def pair_layout(a: TrajView, b: TrajView, task: str, layout: str) -> tuple[np.ndarray, Extent]:
    """(offset of B in scene units, extent of both): overlaid B stays put; side by side B moves east of A
    with a gap and is centred on A north-south, each flight keeping its own ground frame."""
    land = task == "land"
    ea, eb = extent([a], include_runway=land), extent([b], include_runway=land)
    off = np.zeros(3)
    if layout == LAYOUTS[0]:
        gap = max(1.0, 0.15 * max(ea.size, eb.size))
        off[0] = float(ea.hi[0] - eb.lo[0]) + gap
        off[1] = float(ea.centre[1] - eb.centre[1])
    lo = np.minimum(ea.lo, eb.lo + off)
    hi = np.maximum(ea.hi, eb.hi + off)
    return off, Extent(lo, hi)


def pair_camera(ext: Extent, aspect: float = 1.6) -> Pose:
    """(camera position, look-at point) of the oblique view of both flights from the south-south-west.

    Unlike the viewer's overview (which looks at the ground under a whole run) it aims at the flights'
    mid-height and frames their horizontal extent, backing off for narrow views (`aspect` = width /
    height of the 3D view), so two flights at altitude fill the picture.
    """
    c = ext.centre.astype(np.float64).copy()
    d = 0.85 * ext.size * max(1.0, 1.25 / max(float(aspect), 0.2))
    # from the south-south-west, so side-by-side flights (B east of A) spread across the picture
    return c + np.array([-0.25 * d, -0.85 * d, 0.45 * d]), c


@dataclass
class ShownPair:
    """The pair on screen, with everything its drawing needs."""

    pair: Pair
    a: TrajView
    b: TrajView
    sa: dict[str, np.ndarray]
    sb: dict[str, np.ndarray]
    offset: np.ndarray
    ext: Extent

    @property
    def t_max(self) -> float:
        """Seconds of the longer flight."""
        return float(max(self.a.length, self.b.length))

    def details(self) -> str:
        """The ids behind A and B (markdown, for the collapsed "Details" folder)."""
        p = self.pair
        ea = "" if self.a.episode is None else f" (episode {escape.markdown(str(self.a.episode))})"
        eb = "" if self.b.episode is None else f" (episode {escape.markdown(str(self.b.episode))})"
        return (f"A = trajectory {p.a}{ea}, {self.a.length} s  \n"
                f"B = trajectory {p.b}{eb}, {self.b.length} s  \nfrom: {escape.markdown(p.source)}")


class PairScene:
    """The 3D scene and the strip charts of one labelling page (`shown`: the pair drawn, or None).

    Every method runs under the page's lock (`jetx.viz.scene.playback`).
    """

    def __init__(self, server: Any, task: str) -> None:
        self.server, self.task = server, task
        self.layout = LAYOUTS[0]
        self.shown: ShownPair | None = None
        scene = server.scene
        scene.set_up_direction("+z")
        scene.configure_default_lights(enabled=True, cast_shadow=False)
        mesh = jet_mesh()
        verts = mesh.vertices / SCENE_UNIT_M
        self.frames = {side: scene.add_frame(f"/{side}", show_axes=False) for side, _, _ in SIDES}
        self.jets: dict[str, Any] = {}
        for side, ej_rgb, rj_rgb in SIDES:
            for jet, rgb in (("ej", ej_rgb), ("rj", rj_rgb)):
                self.jets[side + jet] = scene.add_mesh_simple(
                    f"/{side}/{jet}", verts, mesh.faces, color=rgb, flat_shading=True, scale=JET_SIZE,
                    cast_shadow=False, receive_shadow=False, visible=False)
            letter = side.upper()
            scene.add_label(f"/{side}/ej/label", letter, position=(0.0, 0.0, 0.006), font_screen_scale=1.4)
            scene.add_label(f"/{side}/rj/label", f"{letter}: RJ", position=(0.0, 0.0, 0.006),
                            font_screen_scale=0.7)
        cam = server.initial_camera
        cam.up = (0.0, 0.0, 1.0)
        cam.near = 0.002
        cam.far = 2000.0
        self.plots: dict[str, Any] = {}

    # -- the pair --------------------------------------------------------------------------------------

    def show(self, pair: Pair, a: TrajView, b: TrajView) -> ShownPair:
        """Draw `pair` (A = `a`, B = `b`) in the current layout."""
        off, ext = pair_layout(a, b, self.task, self.layout)
        self.shown = ShownPair(pair, a, b, strip_series(a), strip_series(b), off, ext)
        self.draw()
        return self.shown

    def set_layout(self, layout: str) -> None:
        """Side by side or overlaid: the pair on screen is drawn again."""
        self.layout = layout
        shown = self.shown
        if shown is not None:
            shown.offset, shown.ext = pair_layout(shown.a, shown.b, self.task, layout)
            self.draw()

    def draw(self) -> None:
        """Paths, ground and start labels of the pair on screen; the jets move in `pose`."""
        shown = self.shown
        if shown is None:
            return
        scene = self.server.scene
        runway = ((0.0, 0.0), (float(shown.offset[0]), float(shown.offset[1]))) if self.task == "land" else ()
        if self.layout == LAYOUTS[1]:
            runway = runway[:1]
        add_ground(scene, shown.ext, self.task, runway_shifts=runway or ((0.0, 0.0),))
        self.frames["a"].position = (0.0, 0.0, 0.0)
        self.frames["b"].position = tuple(float(v) for v in shown.offset)
        for (side, ej_rgb, rj_rgb), view in zip(SIDES, (shown.a, shown.b)):
            seg, _ = segments(view.ej, SELECTED_SAMPLES_PER_STEP)
            scene.add_line_segments(f"/{side}/ej_path", seg, ej_rgb, thickness=4.0, thickness_units="screen")
            rseg, _ = segments(view.rj, RJ_SAMPLES_PER_STEP)
            moving = np.linalg.norm(rseg[:, 1] - rseg[:, 0], axis=1) > 1e-6 if len(rseg) else np.zeros(0, bool)
            if np.any(moving):
                scene.add_line_segments(f"/{side}/rj_path", rseg[moving], rj_rgb, thickness=2.0,
                                        thickness_units="screen")
            else:
                scene.add_line_segments(f"/{side}/rj_path", np.zeros((1, 2, 3), np.float32), rj_rgb,
                                        thickness=0.1, thickness_units="screen", visible=False)
            start = to_scene(view.states[0, 0:3])
            scene.add_label(f"/{side}/start", f"{side.upper()} start", position=tuple(float(v) for v in start),
                            font_screen_scale=0.8)
            for jet in ("ej", "rj"):
                self.jets[side + jet].visible = True
        pos, look = pair_camera(shown.ext)
        cam = self.server.initial_camera
        cam.position = tuple(float(v) for v in pos)
        cam.look_at = tuple(float(v) for v in look)

    def hide(self) -> None:
        """Nothing to answer: no pair on screen."""
        self.shown = None
        for handle in self.jets.values():
            handle.visible = False
        scene = self.server.scene
        for side, _, _ in SIDES:
            for part in ("ej_path", "rj_path", "start"):
                scene.remove_by_name(f"/{side}/{part}")

    # -- the clock's callbacks -------------------------------------------------------------------------

    def duration(self) -> float | None:
        """Seconds of the pair on screen (None: no pair)."""
        return None if self.shown is None else self.shown.t_max

    def pose(self, t: float) -> None:
        """Both flights' jets at flight time t (s)."""
        shown = self.shown
        if shown is None:
            return
        for side, view in (("a", shown.a), ("b", shown.b)):
            for jet, track in (("ej", view.ej), ("rj", view.rj)):
                handle = self.jets[side + jet]
                handle.position = tuple(to_scene(track.position(t)).tolist())
                handle.wxyz = tuple(track.quaternion(t).tolist())

    def time_text(self, t: float) -> str:
        """The line under the view options: the time and which flights have ended."""
        shown = self.shown
        if shown is None:
            return ""
        ended = [s.upper() for s, v in (("a", shown.a), ("b", shown.b)) if t > v.length + 1e-9]
        text = f"t = {t:4.1f} s of A {shown.a.length} s, B {shown.b.length} s"
        return text + (f" · {' and '.join(ended)} ended" if ended else "")

    def preset(self, mode: str, client: Any) -> Pose | None:
        """Overview: both flights obliquely; Top: straight above them; other modes are not presets."""
        if self.shown is None:
            return None
        if mode == "Overview":
            return pair_camera(self.shown.ext, float(client.camera.aspect or 1.6))
        if mode == "Top":
            return top_camera(self.shown.ext, float(client.camera.fov))
        return None

    def chased(self, mode: str) -> tuple[TrajView, np.ndarray] | None:
        """The flight a chase mode follows and its offset in the scene (None for other modes)."""
        shown = self.shown
        if shown is None or not mode.startswith("Chase"):
            return None
        return (shown.a, np.zeros(3)) if mode == "Chase A" else (shown.b, shown.offset)

    # -- the strip charts ------------------------------------------------------------------------------

    def add_strip(self, gui: Any) -> Any:
        """The strip of key quantities over time, in its own panel (returned): answers and curves both in sight."""
        panel = gui.add_panel()
        with panel.add_tab("Over time"):
            for key, title, unit in STRIP:
                self.plots[key] = gui.add_uplot(
                    data=(np.zeros(2), np.zeros(2), np.zeros(2), np.full(2, np.nan), np.full(2, np.nan)),
                    series=({"label": "t (s)"},
                            {"label": "A", "stroke": "#1e5ac8", "width": 2, "points": {"show": False}},
                            {"label": "B", "stroke": "#e1730f", "width": 2, "points": {"show": False}},
                            {"label": "A now", "stroke": "#1e5ac8", "width": 0,
                             "points": {"show": True, "size": 8, "fill": "#1e5ac8"}},
                            {"label": "B now", "stroke": "#e1730f", "width": 0,
                             "points": {"show": True, "size": 8, "fill": "#e1730f"}}),
                    title=f"{title} ({unit})", height=150, legend={"show": False})
        return panel

    def update_strip(self, t: float, force: bool = False) -> None:
        """The strip at flight time t (s); `force` also sets each chart's ranges (a new pair)."""
        shown = self.shown
        if shown is None:
            return
        data = strip_data(shown.sa, shown.sb, t)
        for key, title, unit in STRIP:
            x, ya, yb, na, nb = data[key]
            k = int(np.searchsorted(x, min(t, x[-1])))
            va = "ended" if math.isnan(na[k]) else f"{na[k]:.0f}" if unit == "m" else f"{na[k]:.1f}"
            vb = "ended" if math.isnan(nb[k]) else f"{nb[k]:.0f}" if unit == "m" else f"{nb[k]:.1f}"
            plot = self.plots[key]
            if force:
                # Fixed ranges: uPlot's auto-range breaks on the NaN that marks an ended flight.
                plot.scales = strip_scales(shown.sa[key], shown.sb[key], shown.t_max)
            plot.data = (x, ya, yb, na, nb)
            plot.title = f"{title} ({unit}) · A {va} · B {vb}"
