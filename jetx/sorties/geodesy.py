"""Recorded geodetic poses into jetx's local frame (WGS84, through pymap3d).

jetx's state frame is flat: x east, y north, z height above the ground, origin set by the task. A recorded
sortie is placed in such a frame about a stated origin (`LocalFrame`):

* Horizontal position: the local east-north-up (ENU) coordinates of the WGS84 point about the origin
  (pymap3d.geodetic2enu), x = east, y = north; for Land the frame is turned about the vertical so that
  the runway heading is +y, as in the Land task.
* Height: z = altitude - the origin's altitude. ACMI altitudes are above mean sea level, so with the
  default origin altitude 0 the Follow and Chase feature ``alt`` is the height above sea level (the
  terrain under a recording is not known); Land's origin is the runway threshold point, so ``alt`` is
  the height above the runway. z is not the ENU "up" coordinate, which drops below the local horizontal
  by d^2 / 2R (0.7 m at 3 km): heights stay heights, as in the simulator.
* Attitude: the recorded roll, pitch and yaw (degrees, yaw from true north at the jet) give the forward
  and up axes in the ENU frame *at the jet*; they are carried into the origin's ENU frame through
  Earth-centred coordinates (pymap3d.enu2uvw / uvw2enu), which removes the meridian convergence (0.06
  degrees of heading 5 km east of the origin at 54 N).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from jetx.errors import JetxError


@dataclass(frozen=True)
class LocalFrame:
    """A local frame's origin (deg, deg, m above MSL) and the heading of its +y axis (deg from true north)."""

    lat: float
    lon: float
    alt: float = 0.0
    heading_deg: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lat) and -90.0 <= self.lat <= 90.0 and math.isfinite(self.lon)
                and -180.0 <= self.lon <= 360.0 and math.isfinite(self.alt) and math.isfinite(self.heading_deg)):
            raise JetxError(f"local frame origin ({self.lat}, {self.lon}, {self.alt} m, heading {self.heading_deg}) "
                            "is not a place on the Earth")

    def _turn(self, v: np.ndarray) -> np.ndarray:
        """ENU components [..., 3] -> this frame's (heading along +y)."""
        if self.heading_deg == 0.0:
            return v
        h = math.radians(self.heading_deg)
        c, s = math.cos(h), math.sin(h)
        x, y = v[..., 0], v[..., 1]
        return np.stack([x * c - y * s, x * s + y * c, v[..., 2]], axis=-1)

    def positions(self, lla: np.ndarray) -> np.ndarray:
        """Geodetic (lat deg, lon deg, alt m) [n, 3] -> local (x, y, z) metres [n, 3]."""
        import pymap3d

        e, n, _ = pymap3d.geodetic2enu(lla[:, 0], lla[:, 1], lla[:, 2], self.lat, self.lon, self.alt)
        return self._turn(np.column_stack([e, n, lla[:, 2] - self.alt]))

    def axes(self, lla: np.ndarray, rpy_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Forward and up unit axes [n, 3] in this frame from roll, pitch, yaw (deg) recorded at `lla`."""
        import pymap3d

        fwd, up = axes_from_euler(np.radians(rpy_deg[:, 0]), np.radians(rpy_deg[:, 1]), np.radians(rpy_deg[:, 2]))
        out = []
        for v in (fwd, up):
            u, w, z = pymap3d.enu2uvw(v[:, 0], v[:, 1], v[:, 2], lla[:, 0], lla[:, 1])
            e, n, upc = pymap3d.uvw2enu(u, w, z, self.lat, self.lon)
            out.append(self._turn(np.column_stack([e, n, upc])))
        return out[0], out[1]

    def directions(self, v_enu_at_origin: np.ndarray) -> np.ndarray:
        """Vectors [..., 3] given in the origin's ENU frame -> this frame (the heading turn only)."""
        return self._turn(v_enu_at_origin)


def axes_from_euler(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Forward and up unit axes [n, 3] in ENU from roll, pitch, heading (rad; heading clockwise from north).

    The arithmetic of `jetx.trainer.flight.sim.axes_from_euler`, on arrays."""
    cph, sph = np.cos(roll), np.sin(roll)
    cth, sth = np.cos(pitch), np.sin(pitch)
    cps, sps = np.cos(yaw), np.sin(yaw)
    fwd = np.column_stack([cth * sps, cth * cps, sth])
    up = np.column_stack([-(cph * sth * sps - sph * cps), -(cph * sth * cps + sph * sps), cph * cth])
    return fwd, up
