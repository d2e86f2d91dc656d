"""What the two viser apps (`jetx view` and `jetx label`) share to play a flight: the frame clock, the
playback time and moving a client's camera."""

from __future__ import annotations

import threading
import time
from typing import Any, Callable, ContextManager, Iterator

import numpy as np

# A frame that comes late (the machine was busy, or a GUI callback held the lock) advances the flight by
# at most this much, so playback slows down instead of jumping.
MAX_FRAME_DT_S = 0.25
# GUI updates (time slider, strip plots) per second during playback: each one re-renders the browser's
# side panel, which would cost more than the 3D frame itself at the full frame rate.
SLIDER_HZ = 4.0


def playback_frames(stop: threading.Event, lock: ContextManager[Any], fps: Callable[[], float]
                    ) -> Iterator[tuple[float, float]]:
    """(now, dt) every 1 / fps() s until `stop` is set, the body of the caller's loop running with `lock` held.

    The clock is read under the lock: time spent waiting for it (a filter change rebuilding the paths)
    must not turn into a jump of the playback; dt (seconds of wall time since the last frame) is capped
    at MAX_FRAME_DT_S.
    """
    last = time.perf_counter()
    while not stop.wait(1.0 / max(fps(), 1.0)):
        with lock:
            now = time.perf_counter()
            dt, last = min(now - last, MAX_FRAME_DT_S), now
            yield now, dt


def advance(t: float, dt: float, speed: float, t_max: float, loop: bool) -> tuple[float, bool]:
    """Playback time after `dt` s of wall time at `speed` x real time, and whether playback goes on.

    Times are flight seconds; past `t_max` the time wraps to 0 when `loop`, else stops at `t_max`.
    """
    t = t + dt * speed
    if t < t_max:
        return t, True
    return (0.0, True) if loop else (float(t_max), False)


def move_camera(client: Any, pos: np.ndarray, look: np.ndarray) -> None:
    """Put a viser client's camera at `pos` looking at `look` (scene units), z up, in one update."""
    with client.atomic():
        client.camera.up_direction = (0.0, 0.0, 1.0)
        client.camera.position = tuple(float(v) for v in pos)
        client.camera.look_at = tuple(float(v) for v in look)
