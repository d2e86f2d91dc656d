"""Numpy-only scene content of the web viewer: coloured path segments, scene extent, camera poses.

Kept apart from the viser wiring so it can be tested and reused without a server.

Scene scale: **1 scene unit = 1 km** (`SCENE_UNIT_M`), z up, the local ENU frame of the states (x east,
y north). Trajectories span a few km, so kilometres keep coordinates small (WebGL works in float32) and
make the ground grid read directly as 1 km squares. Aircraft are drawn `size` times life size (default
10: a 150 m long jet), otherwise a 15 m jet would be a sub-pixel dot over a 5 km path.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from jetx.viz.scene.geometry import JetTrack
from jetx.viz.colors import leaf_colors, return_colors
from jetx.viz.scene.run_view import RunView, TrajView

SCENE_UNIT_M = 1000.0
# Hermite sub-samples per 1 s step, before simplification. Every segment costs frame time in software
# WebGL (see docs/viewer.md), so the overview of all trajectories is simplified to SIMPLIFY_TOL_M.
EJ_SAMPLES_PER_STEP = 4
RJ_SAMPLES_PER_STEP = 4
SELECTED_SAMPLES_PER_STEP = 8
SIMPLIFY_TOL_M = 5.0  # largest deviation of a simplified overview path from the flown one (< 1 px overview)
RJ_PATH_RGB = (150, 150, 150)
COLOR_MODES = ("leaf", "oracle return", "predicted return")

# An illustrative runway for Land: the state origin is the touchdown point on the centre line and the
# runway runs along +y (jetx.trainer.flight.state). 3000 m x 45 m, touchdown 300 m past the threshold.
RUNWAY_LENGTH_M = 3000.0
RUNWAY_WIDTH_M = 45.0
RUNWAY_THRESHOLD_Y_M = -300.0


def to_scene(points_m: np.ndarray) -> np.ndarray:
    """Metres in the state frame -> scene units (km), float32 for WebGL."""
    return (np.asarray(points_m, dtype=np.float64) / SCENE_UNIT_M).astype(np.float32)


def simplify(points: np.ndarray, tol: float) -> np.ndarray:
    """Indices of the points kept by Ramer-Douglas-Peucker at tolerance `tol` (always both ends).

    Every dropped point lies within `tol` of the segment that replaces it.
    """
    n = len(points)
    if n <= 2:
        return np.arange(n)
    keep = np.zeros(n, dtype=bool)
    keep[0] = keep[-1] = True
    stack = [(0, n - 1)]
    while stack:
        i, j = stack.pop()
        if j <= i + 1:
            continue
        a, b = points[i], points[j]
        ab = b - a
        L2 = float(ab @ ab)
        mid = points[i + 1 : j]
        if L2 < 1e-18:
            d = np.linalg.norm(mid - a, axis=1)
        else:
            u = np.clip((mid - a) @ ab / L2, 0.0, 1.0)
            d = np.linalg.norm(mid - (a + u[:, None] * ab), axis=1)
        k = int(np.argmax(d))
        if d[k] > tol:
            m = i + 1 + k
            keep[m] = True
            stack += [(i, m), (m, j)]
    return np.flatnonzero(keep)


def simplified_segments(track: JetTrack, per_step: int, steps_key: np.ndarray | None,
                        tol_m: float = SIMPLIFY_TOL_M) -> tuple[np.ndarray, np.ndarray]:
    """Like `segments`, simplified within runs of equal `steps_key` (e.g. the leaf), so colours stay exact.

    Returns (segments [N, 2, 3] in scene units, step index of each segment's start).
    """
    pts, step = track.dense_path(per_step)
    if len(pts) < 2:
        return np.zeros((0, 2, 3), np.float32), np.zeros(0, np.int64)
    key = np.zeros(len(step), np.int64) if steps_key is None else np.asarray(steps_key)[step]
    # Runs of one key over the segment starts; a run's polyline includes the next run's first point.
    bounds = np.flatnonzero(np.diff(key[:-1])) + 1
    starts = np.r_[0, bounds]
    ends = np.r_[bounds, len(pts) - 1]
    seg_list, step_list = [], []
    for s0, e0 in zip(starts, ends):
        idx = s0 + simplify(pts[s0 : e0 + 1], tol_m)
        p = to_scene(pts[idx])
        seg_list.append(np.stack([p[:-1], p[1:]], axis=1))
        step_list.append(step[idx[:-1]])
    return np.concatenate(seg_list), np.concatenate(step_list)


def segments(track: JetTrack, per_step: int) -> tuple[np.ndarray, np.ndarray]:
    """Line segments [N, 2, 3] (scene units) along a track and the step index of each segment."""
    pts, step = track.dense_path(per_step)
    pts = to_scene(pts)
    if len(pts) < 2:
        return np.zeros((0, 2, 3), np.float32), np.zeros(0, np.int64)
    return np.stack([pts[:-1], pts[1:]], axis=1), step[:-1]


@dataclass
class PathBatch:
    """All shown trajectories' paths as one segment list each (one draw call per jet in the browser)."""

    ej_points: np.ndarray  # [N, 2, 3] float32
    ej_colors: np.ndarray  # [N, 3] uint8, one colour per segment
    rj_points: np.ndarray  # [M, 2, 3] float32
    ej_owner: np.ndarray  # [N] trajectory id of each EJ segment

    @property
    def n_segments(self) -> int:
        return int(self.ej_points.shape[0] + self.rj_points.shape[0])

    def combined(self) -> tuple[np.ndarray, np.ndarray]:
        """EJ and RJ segments in one list with per-segment colours (RJ grey): one draw call for all."""
        rj_cols = np.broadcast_to(np.array(RJ_PATH_RGB, dtype=np.uint8), (len(self.rj_points), 3))
        return (np.concatenate([self.ej_points, self.rj_points]),
                np.concatenate([self.ej_colors, rj_cols]).astype(np.uint8))


def segment_colors(traj: TrajView, step: np.ndarray, mode: str, ranges: dict[str, tuple[float, float]]) -> np.ndarray:
    """uint8 [N, 3] colour of each segment of `traj` under colour `mode` (see COLOR_MODES)."""
    if mode == "leaf":
        leaves = traj.leaves[step] if traj.length else np.zeros(len(step), np.int64)
        return leaf_colors(leaves)
    kind = "oracle" if mode == "oracle return" else "predicted"
    value = traj.return_of(kind)
    lo, hi = ranges[kind]
    return np.broadcast_to(return_colors(np.array(value), lo, hi), (len(step), 3))


def return_ranges(run: RunView) -> dict[str, tuple[float, float]]:
    """Min and max of oracle and predicted returns over the whole run (colour scales stay put under filters)."""
    out = {}
    for kind in ("oracle", "predicted"):
        r = run.returns(kind)
        r = r[np.isfinite(r)]
        out[kind] = (float(r.min()), float(r.max())) if len(r) else (0.0, 1.0)
    return out


class PathCache:
    """Simplified overview segments per trajectory, computed once per trajectory and colouring kind.

    Simplifying takes about a millisecond per path, so filters and colour changes only re-colour and
    concatenate cached segments.
    """

    def __init__(self) -> None:
        self._ej: dict[tuple[int, bool], tuple[np.ndarray, np.ndarray]] = {}
        self._rj: dict[int, np.ndarray] = {}

    def ej(self, t: TrajView, by_leaf: bool) -> tuple[np.ndarray, np.ndarray]:
        """EJ segments of `t` and their step indices, split at leaf changes when `by_leaf`."""
        key = (t.id, by_leaf)
        if key not in self._ej:
            self._ej[key] = simplified_segments(t.ej, EJ_SAMPLES_PER_STEP, t.leaves if by_leaf else None)
        return self._ej[key]

    def rj(self, t: TrajView) -> np.ndarray:
        """RJ segments of `t` (none where RJ stands still, as in Land)."""
        if t.id not in self._rj:
            rseg, _ = simplified_segments(t.rj, RJ_SAMPLES_PER_STEP, None)
            moving = np.linalg.norm(rseg[:, 1] - rseg[:, 0], axis=1) > 1e-6
            self._rj[t.id] = rseg[moving]
        return self._rj[t.id]

    def batch(self, trajs: Sequence[TrajView], mode: str, ranges: dict[str, tuple[float, float]],
              with_rj: bool = True) -> PathBatch:
        """One PathBatch for `trajs` coloured by `mode` (see COLOR_MODES)."""
        ej_p, ej_c, rj_p, own = [], [], [], []
        for t in trajs:
            seg, step = self.ej(t, mode == "leaf")
            if len(seg):
                ej_p.append(seg)
                ej_c.append(segment_colors(t, step, mode, ranges))
                own.append(np.full(len(seg), t.id))
            if with_rj:
                rj_p.append(self.rj(t))
        return PathBatch(
            ej_points=np.concatenate(ej_p) if ej_p else np.zeros((0, 2, 3), np.float32),
            ej_colors=np.concatenate(ej_c) if ej_c else np.zeros((0, 3), np.uint8),
            rj_points=np.concatenate(rj_p) if rj_p else np.zeros((0, 2, 3), np.float32),
            ej_owner=np.concatenate(own) if own else np.zeros(0, np.int64),
        )


@dataclass(frozen=True)
class Extent:
    """Axis-aligned bounds of the scene content, scene units."""

    lo: np.ndarray
    hi: np.ndarray

    @property
    def centre(self) -> np.ndarray:
        return 0.5 * (self.lo + self.hi)

    @property
    def size(self) -> float:
        """The larger horizontal side, at least 1 km."""
        return float(max(self.hi[0] - self.lo[0], self.hi[1] - self.lo[1], 1.0))


def extent(trajs: Sequence[TrajView], include_runway: bool = False) -> Extent:
    """Bounds of both jets' recorded positions over `trajs` (and the runway for Land)."""
    pts = [to_scene(t.states[:, 0:3]) for t in trajs] + [to_scene(t.states[:, 19:22]) for t in trajs]
    if include_runway:
        pts.append(to_scene(np.array([[0.0, RUNWAY_THRESHOLD_Y_M, 0.0],
                                      [0.0, RUNWAY_THRESHOLD_Y_M + RUNWAY_LENGTH_M, 0.0]])))
    if not pts:
        return Extent(np.array([-1.0, -1.0, 0.0]), np.array([1.0, 1.0, 1.0]))
    allp = np.concatenate(pts).astype(np.float64)
    allp = allp[np.all(np.isfinite(allp), axis=1)]
    if len(allp) == 0:
        return Extent(np.array([-1.0, -1.0, 0.0]), np.array([1.0, 1.0, 1.0]))
    return Extent(allp.min(axis=0), allp.max(axis=0))


def grid_segments(ext: Extent, cell_km: float = 1.0, section_every: int = 5,
                  margin: float = 0.2) -> tuple[np.ndarray, np.ndarray, float, tuple[float, float]]:
    """Ground grid lines at z = 0 around the extent: (segments [N, 2, 3], colours [N, 3], width, centre).

    Cells are `cell_km` square; every `section_every`-th line is darker. Lines sit on whole kilometres of
    the state frame, so a grid line through the origin is the touchdown / start point's east or north line.
    """
    half = 0.5 * ext.size * (1.0 + 2.0 * margin)
    n = int(np.ceil(half / (cell_km * section_every))) * section_every
    cx, cy = float(np.round(ext.centre[0])), float(np.round(ext.centre[1]))
    ticks = np.arange(-n, n + 1) * cell_km
    lo, hi = -n * cell_km, n * cell_km
    segs, cols = [], []
    for k, d in enumerate(ticks):
        colour = (165, 170, 160) if (k - n) % section_every == 0 else (215, 218, 210)
        segs.append([[cx + d, cy + lo, 0.0], [cx + d, cy + hi, 0.0]])
        segs.append([[cx + lo, cy + d, 0.0], [cx + hi, cy + d, 0.0]])
        cols += [colour, colour]
    return np.array(segs, np.float32), np.array(cols, np.uint8), 2.0 * n * cell_km, (cx, cy)


def chase_camera(pos_m: np.ndarray, fwd: np.ndarray, distance_km: float) -> tuple[np.ndarray, np.ndarray]:
    """(camera position, look-at point) in scene units behind and a little above EJ.

    The camera trails along the horizontal part of the nose direction with world up kept up, as a chase
    plane would fly: the horizon stays level while the jet banks in front of it.
    """
    p = to_scene(pos_m).astype(np.float64)
    f = np.asarray(fwd, dtype=np.float64)
    fh = np.array([f[0], f[1], 0.0])
    n = np.linalg.norm(fh)
    fh = fh / n if n > 1e-6 else np.array([0.0, 1.0, 0.0])
    cam = p - distance_km * fh + np.array([0.0, 0.0, 0.3 * distance_km])
    look = p + 0.5 * distance_km * fh
    return cam, look


def top_camera(ext: Extent, fov_rad: float = 75.0 * np.pi / 180.0) -> tuple[np.ndarray, np.ndarray]:
    """(camera position, look-at point) straight above the extent's centre, north up on screen.

    Height fits the larger side into the vertical field of view with a 15 % margin; the tiny southward
    offset keeps the orbit controls' up direction (+z) from being parallel to the view direction.
    """
    c = ext.centre.copy()
    c[2] = 0.0
    h = 1.15 * 0.5 * ext.size / np.tan(0.5 * fov_rad) + float(ext.hi[2])
    return c + np.array([0.0, -1e-3 * h, h]), c


def overview_camera(ext: Extent) -> tuple[np.ndarray, np.ndarray]:
    """(camera position, look-at point) of the initial oblique view from the south-west."""
    c = ext.centre.copy()
    c[2] = 0.0
    d = 0.75 * ext.size + float(ext.hi[2])
    return c + np.array([-0.45 * d, -0.7 * d, 0.55 * d]), c
