"""The ground under a viser flight scene: a 1 km grid, a scale bar, a north arrow and, for Land, runways."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from jetx.viz.scene.glb import line_segments_glb
from jetx.viz.scene.paths import (
    RUNWAY_LENGTH_M,
    RUNWAY_THRESHOLD_Y_M,
    RUNWAY_WIDTH_M,
    SCENE_UNIT_M,
    Extent,
    grid_segments,
)


def add_ground(scene: Any, ext: Extent, task: str, runway_shifts: tuple[tuple[float, float], ...] = ((0.0, 0.0),),
               name: str = "/ground") -> float:
    """Draw the ground under extent `ext` (scene units): grid, 1 km scale bar, north arrow, and for Land a
    runway at each of `runway_shifts` (scene-unit x, y offsets of the state frame's origin); returns the
    grid width in km. The labelling page draws two flights over one ground, with a runway under each.
    """
    # The ground: 1 km grid lines as native GL lines (viser's shader grid costs a full-screen pass).
    gseg, gcol, width, (cx, cy) = grid_segments(ext)
    scene.add_glb(f"{name}/grid", line_segments_glb(gseg, gcol), cast_shadow=False, receive_shadow=False)
    # Scale bar (1 km, east) and north arrow (1 km) just south-west of the flights.
    x0, y0 = math.floor(float(ext.lo[0])) - 0.5, math.floor(float(ext.lo[1])) - 0.5
    bar = np.array([[[x0, y0, 0.0], [x0 + 1.0, y0, 0.0]], [[x0, y0, 0.0], [x0, y0 + 1.0, 0.0]]], np.float32)
    scene.add_line_segments(f"{name}/scale", bar, (20, 20, 20), thickness=3.0, thickness_units="screen")
    scene.add_label(f"{name}/scale/km", "1 km", position=(x0 + 0.5, y0 - 0.15, 0.0), font_screen_scale=0.9)
    scene.add_label(f"{name}/scale/north", "N", position=(x0, y0 + 1.15, 0.0), font_screen_scale=0.9)
    if task == "land":
        length, wid = RUNWAY_LENGTH_M / SCENE_UNIT_M, RUNWAY_WIDTH_M / SCENE_UNIT_M
        yc = (RUNWAY_THRESHOLD_Y_M + 0.5 * RUNWAY_LENGTH_M) / SCENE_UNIT_M
        dashes = np.array([[[0.0, y, 0.0025], [0.0, y + 0.03, 0.0025]]
                           for y in np.arange(RUNWAY_THRESHOLD_Y_M / SCENE_UNIT_M + 0.05,
                                              (RUNWAY_THRESHOLD_Y_M + RUNWAY_LENGTH_M) / SCENE_UNIT_M - 0.05,
                                              0.06)], np.float32)
        for k, (dx, dy) in enumerate(runway_shifts):
            tag = "" if k == 0 else f"_{k}"
            scene.add_box(f"{name}/runway{tag}", color=(60, 60, 64), dimensions=(wid, length, 0.002),
                          position=(dx, yc + dy, 0.001), cast_shadow=False)
            shifted = dashes + np.array([dx, dy, 0.0], np.float32)
            scene.add_line_segments(f"{name}/runway_centreline{tag}", shifted, (245, 245, 245), thickness=1.5,
                                    thickness_units="screen")
            scene.add_label(f"{name}/runway_label{tag}", "runway (touchdown = RJ)", position=(dx + 0.08, dy, 0.0),
                            font_screen_scale=0.8)
    return width
