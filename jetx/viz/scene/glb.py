"""A minimal glTF 2.0 binary (GLB) writer for coloured 1-pixel line segments.

Why: viser's `add_line_segments` draws every segment as a screen-space quad (three's LineSegments2), whose
vertex work dominates a frame in software WebGL once a run's 200 trajectories give ~20 000 segments. A GLB
whose primitive has mode LINES becomes a plain `THREE.LineSegments` (native GL lines, one pixel wide),
which costs a fraction of that, so the overview of all trajectories uses this and only the chosen
trajectory keeps thick lines.

Colours are given as sRGB bytes and stored as linear floats (glTF vertex colours are linear; three
converts back to sRGB on output), so they match the same colours elsewhere in the viewer.
"""

from __future__ import annotations

import json
import struct

import numpy as np

_GLB_MAGIC = 0x46546C67  # 'glTF'
_CHUNK_JSON = 0x4E4F534A
_CHUNK_BIN = 0x004E4942
_FLOAT = 5126
_ARRAY_BUFFER = 34962
_MODE_LINES = 1


def srgb_to_linear(rgb_u8: np.ndarray) -> np.ndarray:
    """sRGB bytes [..., 3] -> linear float32 in [0, 1] (the IEC 61966-2-1 transfer curve)."""
    c = np.asarray(rgb_u8, dtype=np.float64) / 255.0
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    return lin.astype(np.float32)


def _pad(data: bytes, fill: bytes) -> bytes:
    return data + fill * ((4 - len(data) % 4) % 4)


def line_segments_glb(points: np.ndarray, colors: np.ndarray) -> bytes:
    """GLB bytes of line segments.

    Args:
        points: [N, 2, 3] segment end points (any float type; stored as float32).
        colors: [N, 2, 3] or [N, 3] sRGB bytes (0-255) per end point or per segment.

    Returns:
        A self-contained .glb with one mesh of one LINES primitive (POSITION and COLOR_0).
    """
    pos = np.ascontiguousarray(np.asarray(points, dtype=np.float32).reshape(-1, 3))
    cols = np.asarray(colors)
    if cols.ndim == 2:  # one colour per segment: repeat for both ends
        cols = np.repeat(cols[:, None, :], 2, axis=1)
    col = np.ascontiguousarray(srgb_to_linear(cols.reshape(-1, 3)))
    if pos.shape[0] == 0 or pos.shape != col.shape:
        raise ValueError("line_segments_glb needs at least one segment and one colour per end point")
    pos_bytes, col_bytes = pos.tobytes(), col.tobytes()
    gltf = {
        "asset": {"version": "2.0", "generator": "jetx.viz.scene.glb"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "COLOR_0": 1}, "mode": _MODE_LINES,
                                    "material": 0}]}],
        "materials": [{"pbrMetallicRoughness": {"baseColorFactor": [1.0, 1.0, 1.0, 1.0]}}],
        "buffers": [{"byteLength": len(pos_bytes) + len(col_bytes)}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": len(pos_bytes), "target": _ARRAY_BUFFER},
            {"buffer": 0, "byteOffset": len(pos_bytes), "byteLength": len(col_bytes), "target": _ARRAY_BUFFER},
        ],
        "accessors": [
            {"bufferView": 0, "componentType": _FLOAT, "count": int(pos.shape[0]), "type": "VEC3",
             "min": pos.min(axis=0).tolist(), "max": pos.max(axis=0).tolist()},
            {"bufferView": 1, "componentType": _FLOAT, "count": int(col.shape[0]), "type": "VEC3"},
        ],
    }
    json_chunk = _pad(json.dumps(gltf, separators=(",", ":")).encode("utf-8"), b" ")
    bin_chunk = _pad(pos_bytes + col_bytes, b"\x00")
    total = 12 + 8 + len(json_chunk) + 8 + len(bin_chunk)
    return b"".join([
        struct.pack("<III", _GLB_MAGIC, 2, total),
        struct.pack("<II", len(json_chunk), _CHUNK_JSON), json_chunk,
        struct.pack("<II", len(bin_chunk), _CHUNK_BIN), bin_chunk,
    ])


def read_line_segments_glb(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of `line_segments_glb` (for tests): (points [N, 2, 3] float32, linear colours [N, 2, 3])."""
    magic, version, total = struct.unpack_from("<III", data, 0)
    if magic != _GLB_MAGIC or version != 2 or total != len(data):
        raise ValueError("not a glTF 2.0 binary")
    jlen, jtype = struct.unpack_from("<II", data, 12)
    gltf = json.loads(data[20 : 20 + jlen])
    blen, btype = struct.unpack_from("<II", data, 20 + jlen)
    if jtype != _CHUNK_JSON or btype != _CHUNK_BIN:
        raise ValueError("unexpected GLB chunk layout")
    binary = data[28 + jlen : 28 + jlen + blen]
    out = []
    for acc in gltf["accessors"][:2]:
        view = gltf["bufferViews"][acc["bufferView"]]
        arr = np.frombuffer(binary, dtype=np.float32, count=acc["count"] * 3, offset=view["byteOffset"])
        out.append(arr.reshape(-1, 2, 3))
    return out[0], out[1]
