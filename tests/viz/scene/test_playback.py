"""The playback clock shared by `jetx view` and `jetx label`: a frame that waited for the lock does not jump."""

from __future__ import annotations

import threading
import time

from jetx.viz.scene.playback import MAX_FRAME_DT_S, advance, playback_frames


def test_a_frame_delayed_by_a_held_lock_advances_at_most_the_cap():
    stop, lock = threading.Event(), threading.Lock()
    frames: list[tuple[float, float, bool]] = []

    def hog() -> None:  # a GUI callback holding the lock for a long time
        time.sleep(0.15)
        with lock:
            time.sleep(0.8)

    threading.Thread(target=hog, daemon=True).start()
    t_end = time.perf_counter() + 1.6
    for now, dt in playback_frames(stop, lock, lambda: 50.0):
        frames.append((now, dt, lock.locked()))  # the body runs with the lock held
        if now > t_end:
            stop.set()
    dts = [dt for _, dt, _ in frames]
    assert all(held for _, _, held in frames)
    assert max(dts) <= MAX_FRAME_DT_S + 1e-9  # the 0.8 s wait did not become a 0.8 s jump
    assert max(dts) >= 0.2  # ... but the frame after the wait did see it (capped)
    assert len(frames) > 20 and min(dts) > 0.0


def test_the_clock_is_read_after_the_lock_is_taken():
    # Two frames separated only by a wait for the lock: dt counts from the previous frame's clock
    # reading, taken under the lock, so consecutive dts add up to the wall time between frames.
    stop, lock = threading.Event(), threading.Lock()
    stamps = []
    for now, dt in playback_frames(stop, lock, lambda: 100.0):
        stamps.append((now, dt))
        if len(stamps) == 5:
            stop.set()
    for (t0, _), (t1, dt1) in zip(stamps, stamps[1:]):
        assert abs((t1 - t0) - dt1) < 1e-9


def test_playback_time_wraps_when_looping_and_stops_at_the_end_otherwise():
    assert advance(3.0, 0.5, 2.0, 10.0, loop=False) == (4.0, True)  # 0.5 s of wall time at 2x
    assert advance(9.5, 0.5, 2.0, 10.0, loop=False) == (10.0, False)
    assert advance(9.5, 0.5, 2.0, 10.0, loop=True) == (0.0, True)
    assert advance(9.0, 0.25, 4.0, 10.0, loop=False) == (10.0, False)  # reaching t_max exactly ends it
