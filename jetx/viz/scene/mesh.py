"""The shipped low-poly jet mesh (jetx/assets/jet.obj, made by scripts/make_jet_mesh.py).

Body frame, metres: x forward, y left wing, z up, so `geometry.body_matrix(fwd, up) @ vertex` poses it.
A tiny OBJ reader (vertices and faces only) keeps the viewers free of a mesh-library dependency.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache


import numpy as np

from jetx.errors import JetxError
from jetx.paths import ASSETS_DIR

JET_LENGTH_M = 15.0  # nose to tail of the shipped mesh


@dataclass(frozen=True)
class Mesh:
    """A triangle mesh: vertices [V, 3] float32 (m) and faces [F, 3] int32 (0-based)."""

    vertices: np.ndarray
    faces: np.ndarray

    def vertex_normals(self) -> np.ndarray:
        """Area-weighted vertex normals [V, 3] (for Rerun, which shades with per-vertex normals)."""
        v = self.vertices.astype(np.float64)
        tri = v[self.faces]
        fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        out = np.zeros_like(v)
        for k in range(3):
            np.add.at(out, self.faces[:, k], fn)
        n = np.linalg.norm(out, axis=1, keepdims=True)
        return (out / np.maximum(n, 1e-12)).astype(np.float32)


def parse_obj(text: str, source: str = "mesh") -> Mesh:
    """Vertices and (fan-triangulated) faces of a Wavefront OBJ text; JetxError if malformed."""
    verts: list[list[float]] = []
    faces: list[list[int]] = []
    for lineno, line in enumerate(text.splitlines(), 1):
        parts = line.split()
        if not parts or parts[0].startswith("#"):
            continue
        try:
            if parts[0] == "v":
                verts.append([float(p) for p in parts[1:4]])
            elif parts[0] == "f":
                idx = [int(p.split("/")[0]) for p in parts[1:]]
                idx = [i - 1 if i > 0 else len(verts) + i for i in idx]  # OBJ: 1-based, negative = relative
                faces += [[idx[0], idx[j], idx[j + 1]] for j in range(1, len(idx) - 1)]
        except ValueError:
            raise JetxError(f"{source}: line {lineno} is not a valid OBJ vertex or face: {line.strip()!r}") from None
    v = np.asarray(verts, dtype=np.float32).reshape(-1, 3)
    f = np.asarray(faces, dtype=np.int32).reshape(-1, 3)
    if len(v) == 0 or len(f) == 0 or f.min() < 0 or f.max() >= len(v):
        raise JetxError(f"{source}: no triangles, or a face refers to a vertex that does not exist")
    return Mesh(v, f)


@lru_cache(maxsize=1)
def jet_mesh() -> Mesh:
    """The shipped jet mesh (life size, metres)."""
    ref = ASSETS_DIR / "jet.obj"
    try:
        text = ref.read_text(encoding="utf-8")
    except OSError as exc:
        raise JetxError(f"jetx/assets/jet.obj is missing ({exc}); run scripts/make_jet_mesh.py") from None
    return parse_obj(text, source="jetx/assets/jet.obj")
