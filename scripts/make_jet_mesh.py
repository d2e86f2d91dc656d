#!/usr/bin/env python
"""Generate the low-poly jet mesh the 3D viewers draw (jetx/assets/jet.obj); nothing is downloaded.

The shape is a rough F-16 silhouette at life size: 15 m long, 9.5 m span. Body frame, metres:
x forward (nose at +7.5), y left wing, z up, origin near the centre of gravity, which is the frame
`jetx.viz.scene.geometry.body_matrix` poses. Parts: a fuselage lofted through octagonal sections, a
canopy, two trapezoidal wings, two horizontal stabilisers and a fin, each a closed solid with outward
triangle winding (so single-sided rendering works).

    python scripts/make_jet_mesh.py            # rewrites jetx/assets/jet.obj
    python scripts/make_jet_mesh.py --check    # exit 1 if the shipped file differs from what it would write
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parents[1] / "jetx" / "assets" / "jet.obj"

# Fuselage stations: (x, half-width, half-height, z offset of the section centre).
FUSELAGE = [
    (7.5, 0.0, 0.0, 0.0),
    (6.2, 0.35, 0.32, 0.0),
    (4.5, 0.62, 0.58, 0.05),
    (2.0, 0.80, 0.72, 0.05),
    (-2.0, 0.85, 0.70, 0.0),
    (-5.5, 0.70, 0.60, 0.05),
    (-7.3, 0.50, 0.45, 0.10),
]
N_AROUND = 8


class MeshBuilder:
    """Accumulates vertices and triangles, orienting every triangle away from a given inside point."""

    def __init__(self) -> None:
        self.vertices: list[np.ndarray] = []
        self.faces: list[tuple[int, int, int]] = []

    def add_vertices(self, pts: np.ndarray) -> int:
        base = len(self.vertices)
        self.vertices.extend(np.asarray(pts, dtype=np.float64))
        return base

    def tri(self, a: int, b: int, c: int, inside: np.ndarray) -> None:
        va, vb, vc = (self.vertices[i] for i in (a, b, c))
        normal = np.cross(vb - va, vc - va)
        centre = (va + vb + vc) / 3.0
        if np.dot(normal, centre - inside) < 0:  # pointing inwards: flip the winding
            b, c = c, b
        self.faces.append((a, b, c))

    def quad(self, a: int, b: int, c: int, d: int, inside: np.ndarray) -> None:
        self.tri(a, b, c, inside)
        self.tri(a, c, d, inside)


def add_fuselage(m: MeshBuilder) -> None:
    """Loft octagonal sections; the nose is one vertex, the tail a flat cap."""
    angles = 2 * np.pi * (np.arange(N_AROUND) + 0.5) / N_AROUND
    rings: list[int | list[int]] = []
    for x, hw, hh, zc in FUSELAGE:
        if hw == 0.0:
            rings.append(m.add_vertices(np.array([[x, 0.0, zc]])))
            continue
        pts = np.stack([np.full(N_AROUND, x), hw * np.cos(angles), zc + hh * np.sin(angles)], -1)
        base = m.add_vertices(pts)
        rings.append(list(range(base, base + N_AROUND)))
    for k in range(len(rings) - 1):
        r0, r1 = rings[k], rings[k + 1]
        x_mid = 0.5 * (FUSELAGE[k][0] + FUSELAGE[k + 1][0])
        inside = np.array([x_mid, 0.0, 0.05])
        for j in range(N_AROUND):
            jn = (j + 1) % N_AROUND
            if isinstance(r0, int):  # nose cone
                m.tri(r0, r1[j], r1[jn], inside)
            else:
                m.quad(r0[j], r0[jn], r1[jn], r1[j], inside)
    tail = rings[-1]
    assert isinstance(tail, list)
    inside = np.array([FUSELAGE[-1][0] + 0.5, 0.0, FUSELAGE[-1][3]])
    for j in range(1, N_AROUND - 1):
        m.tri(tail[0], tail[j], tail[j + 1], inside)


def add_slab(m: MeshBuilder, outline: np.ndarray, thickness: float, normal: np.ndarray) -> None:
    """A flat convex plate: the planar polygon `outline` [n, 3] thickened by `thickness` along `normal`."""
    normal = np.asarray(normal, dtype=np.float64) / np.linalg.norm(normal)
    n = len(outline)
    top = m.add_vertices(outline + 0.5 * thickness * normal)
    bot = m.add_vertices(outline - 0.5 * thickness * normal)
    inside = outline.mean(axis=0)
    for j in range(1, n - 1):
        m.tri(top, top + j, top + j + 1, inside)
        m.tri(bot, bot + j, bot + j + 1, inside)
    for j in range(n):
        jn = (j + 1) % n
        m.quad(top + j, top + jn, bot + jn, bot + j, inside)


def add_canopy(m: MeshBuilder) -> None:
    """A bubble canopy: an elongated diamond sitting on the forward fuselage."""
    pts = np.array([
        [5.3, 0.0, 0.55], [3.9, 0.42, 0.62], [3.9, -0.42, 0.62], [3.9, 0.0, 1.15],
        [2.2, 0.38, 0.68], [2.2, -0.38, 0.68], [2.2, 0.0, 1.05], [1.2, 0.0, 0.72],
    ])
    b = m.add_vertices(pts)
    inside = np.array([3.2, 0.0, 0.8])
    for f in [(0, 1, 3), (0, 3, 2), (0, 2, 1), (1, 4, 6), (1, 6, 3), (2, 3, 6), (2, 6, 5), (1, 2, 5),
              (1, 5, 4), (4, 7, 6), (6, 7, 5), (5, 7, 4)]:
        m.tri(b + f[0], b + f[1], b + f[2], inside)


def build() -> tuple[np.ndarray, np.ndarray]:
    """Vertices [V, 3] (m, body frame) and triangles [F, 3] of the jet."""
    m = MeshBuilder()
    add_fuselage(m)
    add_canopy(m)
    up = np.array([0.0, 0.0, 1.0])
    for side in (1.0, -1.0):
        wing = np.array([[1.8, 0.75, 0.0], [-3.6, 0.75, 0.0], [-3.2, 4.75, 0.0], [-1.9, 4.75, 0.0]])
        wing[:, 1] *= side
        add_slab(m, wing, 0.16, up)
        tail = np.array([[-4.9, 0.6, 0.15], [-7.4, 0.6, 0.15], [-7.5, 2.8, 0.05], [-6.6, 2.8, 0.05]])
        tail[:, 1] *= side
        add_slab(m, tail, 0.10, up)
    fin = np.array([[-3.4, 0.0, 0.6], [-7.2, 0.0, 0.6], [-7.3, 0.0, 3.4], [-6.1, 0.0, 3.4]])
    add_slab(m, fin, 0.12, np.array([0.0, 1.0, 0.0]))
    return np.array(m.vertices), np.array(m.faces, dtype=np.int64)


def to_obj(vertices: np.ndarray, faces: np.ndarray) -> str:
    """Wavefront OBJ text (1-based indices), 4 decimals: millimetres are plenty for a 15 m jet."""
    lines = [
        "# jetx low-poly jet, generated by scripts/make_jet_mesh.py (do not edit by hand)",
        "# body frame, metres: x forward (nose), y left wing, z up; origin near the centre of gravity",
        f"# {len(vertices)} vertices, {len(faces)} triangles",
        "o jet",
    ]
    lines += [f"v {x:.4f} {y:.4f} {z:.4f}" for x, y, z in vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only compare with the shipped file")
    parser.add_argument("--out", type=Path, default=OUT, help=f"output file (default {OUT})")
    args = parser.parse_args()
    text = to_obj(*build())
    if args.check:
        same = args.out.exists() and args.out.read_text() == text
        print("jet mesh up to date" if same else f"{args.out} differs from the generator's output")
        return 0 if same else 1
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    v, f = build()
    print(f"wrote {args.out}: {len(v)} vertices, {len(f)} triangles")
    return 0


if __name__ == "__main__":
    sys.exit(main())
