"""`jetx view`: a viser web viewer of a run's flights, coloured by reward-tree leaf or by return.

Layout of the page: the 3D scene (1 scene unit = 1 km, z up; see `jetx.viz.scene.paths`) shows every shown
trajectory's EJ path (thin, coloured) and RJ path (grey), a ground grid of 1 km squares with a scale bar
and north arrow, and for Land the runway. The chosen trajectory is drawn thick, with both jets' meshes
posed at the playback time. The side panel holds, top to bottom: the run summary, display options and
legend, filters (leaf visited, return range, episode range), playback (trajectory, time slider, play /
pause, speed), the active rule / leaf / rewards / nested-program line at the current time, the whole
story, and camera presets (chase behind EJ, top view, free).

Safety: the page is served by `jetx.web.proxy.GuardedProxy` on 127.0.0.1 unless told otherwise (another
host prints a warning, since the viewer has no authentication), which refuses requests from other sites
(`jetx.web.guard`: ``Host`` and ``Origin`` must be this server's) and checks what browsers send; viser
itself listens on a private Unix socket (`jetx.web.backend`). The run is read once, read-only, and never
written.

Concurrency: viser runs GUI callbacks on its own threads and playback runs on one more; the page follows
the locking rule of `jetx.viz.scene.playback` (one re-entrant lock, `Playback.lock`, for all its state).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from jetx import escape
from jetx.errors import JetxError
from jetx.viz.colors import leaf_reward_text, reward_text
from jetx.viz.scene.glb import line_segments_glb, srgb_to_linear
from jetx.viz.scene.ground import add_ground
from jetx.viz.scene.mesh import jet_mesh
from jetx.viz.colors import hex_color, leaf_color, return_colors, step_reward_colors
from jetx.viz.scene.playback import DEFAULT_FPS, Playback, Pose
from jetx.viz.scene.paths import (
    SCENE_UNIT_M,
    RJ_SAMPLES_PER_STEP,
    SELECTED_SAMPLES_PER_STEP,
    PathCache,
    color_modes,
    default_color_mode,
    extent,
    overview_camera,
    return_ranges,
    segments,
    segment_colors,
    to_scene,
    top_camera,
)
from jetx.viz.scene.run_view import RunView, TrajView
from jetx.viz.scene.step_text import TrajText, fmt_reward
from jetx.web.backend import PrivateViser
from jetx.web.net import check_port_free, local_url
from jetx.web.proxy import GuardedProxy

CAMERA_MODES = ("Chase", "Top", "Free")
EJ_RGB = (30, 90, 200)
RJ_RGB = (200, 50, 40)
NO_TRAJ = "(none shown)"
ANY_LEAF = "any"


class Viewer:
    """A running viewer of one run. Create it, read `url`, call `stop()` (`jetx view` serves it until Ctrl-C).

    Args:
        run: the loaded run (`jetx.viz.scene.run_view.load_run_view`).
        host, port: where to listen (port 0: any free port; `port` then tells which).
        traj: trajectory to select first (default: the best by oracle return).
        leaf: initial leaf filter (only trajectories visiting it are shown).
        fps: playback updates sent per second.
    """

    def __init__(self, run: RunView, host: str = "127.0.0.1", port: int = 8080,
                 traj: int | None = None, leaf: int | None = None, fps: float = DEFAULT_FPS) -> None:
        if not run.trajectories:
            raise JetxError(f"{run.run_dir}: the run has no trajectories to show yet")
        first = run.traj(traj) if traj is not None else None
        if leaf is not None:
            run.check_leaf(leaf)
            if first is not None and not first.visits(leaf):
                raise JetxError(f"trajectory {traj} does not visit leaf {leaf}, so the leaf filter would hide it")
        check_port_free(host, port)
        self.run = run
        self.host = host
        self._ranges = return_ranges(run)
        self._paths = PathCache()
        self._mode = default_color_mode(run)
        self._scale = run.step_reward_scale
        self._shown: list[TrajView] = list(run.trajectories)
        self._selected: TrajView | None = None
        self._text: TrajText | None = None
        self._step = -1
        self._ext = extent(run.trajectories, include_runway=run.task == "land")
        self.n_path_segments = 0

        self._backend = PrivateViser(f"jetx: {run.run_dir.name}", name="jetx view")
        self.server = self._backend.server
        # fps: playback update rate; viser renders on demand, so this caps the frame rate
        self.playback = Playback(self.server, "jetx view", "jetx-view-playback", fps,
                                 duration=lambda: None if self._selected is None else float(self._selected.length),
                                 pose=self._pose, on_time=self._on_time, preset=self._camera_preset,
                                 chased=lambda mode: (self._selected, np.zeros(3))
                                 if mode == "Chase" and self._selected is not None else None)
        self._lock = self.playback.lock
        try:
            self._proxy = GuardedProxy(host, port, backend=self._backend.socket_path, title="jetx view",
                                       name="jetx view")
            self._proxy.start()
            self.port = self._proxy.port
            self._build_scene()
            self._build_gui()
            if leaf is not None:
                self._leaf_dd.value = str(leaf)  # runs the filter callback
            if first is None:
                best = max(self._shown, key=lambda t: (t.oracle_return, -t.id))
                first = best
            self._select(first.id)
            self.server.on_client_connect(self.playback.on_connect)
            self.server.on_client_disconnect(self.playback.on_disconnect)
        except BaseException:
            if hasattr(self, "_proxy"):
                self._proxy.stop()
            self._backend.stop()
            raise
        self.playback.start()

    # -- lifecycle -----------------------------------------------------------------------------------

    @property
    def url(self) -> str:
        """The address to open in a browser (on this machine for a wildcard host such as 0.0.0.0)."""
        return local_url(self.host, self.port)

    @property
    def fps(self) -> float:
        """Playback updates sent per second (settable)."""
        return self.playback.fps

    @fps.setter
    def fps(self, value: float) -> None:
        self.playback.fps = float(value)

    @property
    def frames_sent(self) -> int:
        """Playback frames that moved the jets (the benchmark reads it)."""
        return self.playback.frames_sent

    def stop(self) -> None:
        """Stop playback and the server; returns when both threads have ended."""
        if self.playback.stop_event.is_set():
            return
        self.playback.stop()
        self._proxy.stop()
        self._backend.stop()

    def __enter__(self) -> "Viewer":
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- scene ---------------------------------------------------------------------------------------

    def _build_scene(self) -> None:
        scene = self.server.scene
        scene.set_up_direction("+z")
        # Shadows would re-render the scene into a shadow map every frame: too dear in software WebGL.
        scene.configure_default_lights(enabled=True, cast_shadow=False)
        ext = self._ext
        self.grid_width_km = add_ground(scene, ext, self.run.task)
        mesh = jet_mesh()
        verts = mesh.vertices / SCENE_UNIT_M
        self._ej = scene.add_mesh_simple("/jets/ej", verts, mesh.faces, color=EJ_RGB, flat_shading=True,
                                         scale=self.playback.size, cast_shadow=False, receive_shadow=False)
        self._rj = scene.add_mesh_simple("/jets/rj", verts, mesh.faces, color=RJ_RGB, flat_shading=True,
                                         scale=self.playback.size, cast_shadow=False, receive_shadow=False)
        # Labels sit above and beside the jets so they do not hide them.
        scene.add_label("/jets/ej/label", "EJ", position=(0.0, 0.0, 0.004), anchor="bottom-left",
                        font_screen_scale=0.8)
        scene.add_label("/jets/rj/label", "RJ", position=(0.0, 0.0, 0.004), anchor="bottom-left",
                        font_screen_scale=0.8)
        self.playback.jets = [self._ej, self._rj]
        self._all_paths: Any = None
        self._sel_ej: Any = None
        self._sel_rj: Any = None
        init_pos, init_look = overview_camera(ext)
        cam = self.server.initial_camera
        cam.position = tuple(init_pos)
        cam.look_at = tuple(init_look)
        cam.up = (0.0, 0.0, 1.0)
        cam.near = 0.002
        cam.far = 2000.0

    def _refresh_paths(self) -> None:
        """Re-send the thin paths of all shown trajectories (one GLB of GL lines: one draw call)."""
        batch = self._paths.batch(self._shown, self._mode, self._ranges, with_rj=self._rj_cb.value,
                                  scale=self._scale)
        self.n_path_segments = batch.n_segments
        if batch.n_segments == 0:
            if self._all_paths is not None:
                self._all_paths.visible = False
            return
        points, colors = batch.combined()
        self._all_paths = self.server.scene.add_glb(
            "/paths/all", line_segments_glb(points, colors), cast_shadow=False, receive_shadow=False,
            visible=not self._only_sel_cb.value,
        )

    def _refresh_selected_paths(self) -> None:
        scene = self.server.scene
        t = self._selected
        if t is None:
            for h in (self._sel_ej, self._sel_rj):
                if h is not None:
                    h.visible = False
            return
        seg, step = segments(t.ej, SELECTED_SAMPLES_PER_STEP)
        # viser hands line vertex colours to three.js as linear values: pre-convert so they show as sRGB.
        cols = np.rint(255.0 * srgb_to_linear(segment_colors(t, step, self._mode, self._ranges,
                                                                      self._scale))).astype(np.uint8)
        self._sel_ej = scene.add_line_segments("/selected/ej", seg, np.repeat(cols[:, None], 2, axis=1),
                                               thickness=6.0, thickness_units="screen")
        rseg, _ = segments(t.rj, RJ_SAMPLES_PER_STEP)
        moving = np.linalg.norm(rseg[:, 1] - rseg[:, 0], axis=1) > 1e-6
        if np.any(moving):
            self._sel_rj = scene.add_line_segments("/selected/rj", rseg[moving], (120, 120, 120), thickness=2.0,
                                                   thickness_units="screen")
        elif self._sel_rj is not None:
            self._sel_rj.visible = False

    # -- GUI -----------------------------------------------------------------------------------------

    def _build_gui(self) -> None:
        gui = self.server.gui
        run = self.run
        tree_txt = (f"tree of {run.leaf_source}, {run.n_leaves} leaves" if run.tree is not None
                    else f"no reward tree (leaves: {run.leaf_source})")
        with gui.add_folder("Run"):
            gui.add_markdown(
                f"**{escape.markdown(run.run_dir.name)}** · {escape.markdown(run.task)} · "
                f"{len(run.trajectories)} trajectories  \n{escape.markdown(tree_txt)}  \n"
                "scene: 1 unit = 1 km; jets drawn larger than life (size below)"
            )
        with gui.add_folder("Display"):
            modes = color_modes(run)
            self._color_dd = gui.add_dropdown("Colour by", modes, initial_value=self._mode)
            self._legend = gui.add_html("")
            self._rj_cb = gui.add_checkbox("RJ paths", True)
            self._only_sel_cb = gui.add_checkbox("Only chosen", False)
            self.playback.add_size_slider(gui)
        with gui.add_folder("Filters"):
            leaves = [ANY_LEAF] + [str(i) for i in range(1, run.n_leaves + 1)]
            self._leaf_dd = gui.add_dropdown("Visits leaf", leaves, initial_value=ANY_LEAF,
                                             disabled=run.n_leaves == 0)
            kinds = ["oracle", "predicted"] if run.tree is not None else ["oracle"]
            self._ret_kind = gui.add_dropdown("Return of", kinds, initial_value="oracle")
            self._ret_sl = gui.add_multi_slider("Return range", *self._return_slider_args("oracle"))
            orders = [t.order for t in run.trajectories]
            lo, hi = min(orders), max(orders)
            self._ep_sl = gui.add_multi_slider("Episodes", min=lo, max=max(hi, lo + 1), step=1,
                                               initial_value=(lo, max(hi, lo + 1)))
            self._count_md = gui.add_markdown("")
        with gui.add_folder("Playback"):
            self._traj_dd = gui.add_dropdown("Trajectory", [NO_TRAJ])
            self.playback.add_controls(gui)
        with gui.add_folder("Now"):
            self._now_md = gui.add_markdown("")
        with gui.add_folder("Story", expand_by_default=False):
            self._story_md = gui.add_markdown("")
        with gui.add_folder("Camera"):
            self.playback.add_camera_buttons(gui, "View", CAMERA_MODES)
            self._cam_md = gui.add_markdown("free camera: drag to orbit, scroll to zoom")

        g = self.playback.guarded
        self._color_dd.on_update(g(self._on_color))
        self._rj_cb.on_update(g(lambda _: self._refresh_paths()))
        self._only_sel_cb.on_update(g(lambda _: self._refresh_paths()))
        self._leaf_dd.on_update(g(lambda _: self._apply_filters()))
        self._ret_kind.on_update(g(self._on_return_kind))
        self._ret_sl.on_update(g(lambda _: self._apply_filters()))
        self._ep_sl.on_update(g(lambda _: self._apply_filters()))
        self._traj_dd.on_update(g(self._on_traj))
        self._update_legend()
        self._apply_filters()

    def _return_slider_args(self, kind: str) -> tuple[float, float, float, tuple[float, float]]:
        lo, hi = self._ranges[kind]
        if hi - lo < 1e-6:  # all returns equal (e.g. a one-leaf tree): a unit-wide range around them
            lo, hi = lo - 0.5, hi + 0.5
        span = hi - lo
        step = 10 ** math.floor(math.log10(span / 200.0))  # about 200-2000 slider positions
        digits = max(0, -int(math.floor(math.log10(step))))
        lo_s = round(math.floor(lo / step) * step, digits)
        hi_s = round(math.ceil(hi / step) * step, digits)
        return lo_s, hi_s, step, (lo_s, hi_s)

    def _on_return_kind(self, _: Any) -> None:
        lo, hi, step, init = self._return_slider_args(self._ret_kind.value)
        # Widen first so the new value is always inside the bounds while the props change.
        self._ret_sl.min = min(lo, self._ret_sl.min)
        self._ret_sl.max = max(hi, self._ret_sl.max)
        self._ret_sl.step = step
        self._ret_sl.value = init
        self._ret_sl.min, self._ret_sl.max = lo, hi

    def _update_legend(self) -> None:
        if self._mode == "leaf":
            tree = self.run.tree
            rows = []
            for leaf in range(1, self.run.n_leaves + 1):
                reward = "" if tree is None else escape.html_text(
                    leaf_reward_text(tree, leaf) if tree.is_linear(leaf) else f"{tree.leaf_reward(leaf):+.2f}")
                rows.append(
                    f'<span style="display:inline-block;width:0.9em;height:0.9em;background:{hex_color(leaf_color(leaf))};'
                    f'margin-right:0.3em;vertical-align:middle"></span>{leaf}&nbsp;{reward}'
                )
            html = '<div style="font-size:0.8em;line-height:1.5;columns:2">' + "<br>".join(rows) + "</div>"
        elif self._mode == "step reward" and self._scale is not None:
            sc = self._scale
            stops = ", ".join(hex_color(tuple(int(c) for c in step_reward_colors(np.array(v), sc)))
                              for v in np.linspace(sc.low, sc.high, 9))
            html = (f'<div style="font-size:0.8em"><div style="height:0.8em;background:linear-gradient(to right, {stops})">'
                    f'</div><span>{reward_text(sc.low)}</span><span style="float:right">{reward_text(sc.high)}</span>'
                    "<div>predicted reward of each step: red low, blue high</div></div>")
        else:
            kind = "oracle" if self._mode == "oracle return" else "predicted"
            lo, hi = self._ranges[kind]
            stops = ", ".join(hex_color(tuple(int(c) for c in return_colors(np.array(v), 0.0, 1.0)))
                              for v in np.linspace(0, 1, 5))
            html = (f'<div style="font-size:0.8em"><div style="height:0.8em;background:linear-gradient(to right, {stops})">'
                    f'</div><span>{lo:+.1f}</span><span style="float:right">{hi:+.1f}</span>'
                    f"<div>{kind} return: red poor, blue good</div></div>")
        self._legend.content = html

    def _on_color(self, _: Any) -> None:
        self._mode = self._color_dd.value
        self._update_legend()
        self._refresh_paths()
        self._refresh_selected_paths()

    # -- filters and selection -----------------------------------------------------------------------

    def filters(self) -> dict[str, Any]:
        """The current filter settings, as `RunView.select` takes them."""
        leaf = None if self._leaf_dd.value == ANY_LEAF else int(self._leaf_dd.value)
        lo, hi = self._ret_sl.value
        e0, e1 = self._ep_sl.value
        return {"leaf": leaf, "return_range": (float(lo), float(hi)), "episode_range": (int(e0), int(e1)),
                "return_kind": self._ret_kind.value}

    @property
    def shown_ids(self) -> list[int]:
        """Ids of the trajectories passing the filters."""
        with self._lock:
            return [t.id for t in self._shown]

    @property
    def selected_id(self) -> int | None:
        """Id of the chosen trajectory."""
        with self._lock:
            return None if self._selected is None else self._selected.id

    @property
    def time(self) -> float:
        """Playback time in seconds."""
        with self._lock:
            return self.playback.t

    @property
    def playing(self) -> bool:
        """Whether playback runs."""
        with self._lock:
            return self.playback.playing

    def _apply_filters(self) -> None:
        self._shown = self.run.select(**self.filters())
        n = len(self._shown)
        self._count_md.content = f"showing **{n}** of {len(self.run.trajectories)} trajectories"
        options = [self._traj_label(t) for t in self._shown] or [NO_TRAJ]
        keep = self._selected is not None and self._selected in self._shown
        self._traj_dd.options = options  # viser keeps the value if still an option, else takes the first
        if keep:
            self._traj_dd.value = self._traj_label(self._selected)  # type: ignore[arg-type]
        elif self._selected is None or self._selected not in self._shown:
            # (assigning the options may already have chosen the first one through the dropdown callback)
            self._select(self._shown[0].id if self._shown else None)
        self._refresh_paths()

    @staticmethod
    def _traj_label(t: TrajView) -> str:
        ep = "" if t.episode is None else f" ep {t.episode}"
        return f"{t.id}{ep} (oracle {t.oracle_return:+.1f})"

    def _on_traj(self, _: Any) -> None:
        value = self._traj_dd.value
        if value == NO_TRAJ:
            self._select(None)
            return
        tid = int(value.split()[0])
        if self._selected is None or tid != self._selected.id:
            self._select(tid)

    def select(self, traj_id: int) -> None:
        """Choose trajectory `traj_id` for playback (it need not pass the filters)."""
        with self._lock:
            self._select(self.run.traj(traj_id).id)

    def _select(self, traj_id: int | None) -> None:
        self.playback.set_playing(False)
        if traj_id is None:
            self._selected, self._text = None, None
            self._ej.visible = self._rj.visible = False
            self._refresh_selected_paths()
            self._now_md.content = "no trajectory passes the filters"
            self._story_md.content = ""
            return
        t = self.run.traj(traj_id)
        self._selected = t
        self._text = TrajText(self.run, t)
        label = self._traj_label(t)
        if label not in self._traj_dd.options:
            self._traj_dd.options = tuple(self._traj_dd.options) + (label,)
        self._traj_dd.value = label
        self._ej.visible = self._rj.visible = True
        self._refresh_selected_paths()
        self._step = -1
        self.playback.load(playing=False)

    # -- playback ------------------------------------------------------------------------------------

    def toggle_play(self) -> None:
        """Play or pause (from the end, play restarts at 0)."""
        with self._lock:
            self.playback.toggle()

    def set_time(self, t: float) -> None:
        """Move playback to t seconds (clamped to the chosen trajectory)."""
        with self._lock:
            self.playback.set_time(float(t))

    def _pose(self, t: float) -> None:
        traj = self._selected
        if traj is not None:
            for handle, track in ((self._ej, traj.ej), (self._rj, traj.rj)):
                handle.position = tuple(to_scene(track.position(t)).tolist())
                handle.wxyz = tuple(track.quaternion(t).tolist())

    def _on_time(self, t: float) -> None:
        traj = self._selected
        step = -1 if traj is None else traj.step_at(t)
        if traj is not None and step != self._step:
            self._step = step
            self._update_now(step)

    def _update_now(self, step: int) -> None:
        traj, text = self._selected, self._text
        if traj is None or text is None:
            return
        info = text.at(step)
        leaf_txt = f"**leaf {info.leaf}**" if info.leaf else "leaf unknown"
        lines = [
            f"step **{info.step}** of {traj.length} (t = {info.step}-{info.step + 1} s) · trajectory {traj.id}",
            f"{leaf_txt} · predicted **{fmt_reward(info.predicted)}** · oracle **{fmt_reward(info.oracle)}**",
        ]
        if info.rule:
            lines.append(f"rule: {escape.markdown(info.rule)}")
        md = "  \n".join(lines)
        if info.program:
            md += "\n\n```text\n" + escape.code_block("\n".join(info.program)) + "\n```"
        self._now_md.content = md
        story = text.program_with_marker(step)
        if text.story is not None:
            head = text.story.to_text().splitlines()[0]
            self._story_md.content = (f"{escape.markdown(head)}\n\n```text\n" + escape.code_block("\n".join(story))
                                      + "\n```")
        else:
            self._story_md.content = "no reward tree: no story"

    # -- cameras -------------------------------------------------------------------------------------

    def _camera_preset(self, mode: str, client: Any) -> Pose | None:
        """Top: straight above the chosen trajectory (or everything shown); other modes are not presets."""
        if mode != "Top":
            return None
        target = [self._selected] if self._selected is not None else self._shown
        ext = extent(target or self.run.trajectories, include_runway=self.run.task == "land")
        return top_camera(ext, float(client.camera.fov))
