"""Geometry, colours, meshes and path preparation of the 3D viewers (no server, no browser)."""

from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from jetx.errors import JetxError
from jetx.viz.scene.geometry import (
    JetTrack,
    axes_from_euler_deg,
    body_matrix,
    euler_deg,
    hermite,
    matrix_to_quat,
    quat_to_matrix,
    slerp,
)
from jetx.viz.scene.glb import line_segments_glb, read_line_segments_glb, srgb_to_linear
from jetx.viz.scene.mesh import jet_mesh, parse_obj
from jetx.viz.colors import leaf_color, leaf_colors, return_colors
from jetx.viz.scene.paths import PathCache, grid_segments, extent, simplify, simplified_segments, return_ranges
from jetx.viz.scene.run_view import load_run_view
from jetx.viz.scene.sample_run import make_sample_run
from jetx.viz.scene.step_text import TrajText

ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def chase_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_sample_run(tmp_path_factory.mktemp("flights") / "chase", task="chase", n_trajectories=12, seed=3)


def random_axes(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    f = rng.normal(size=(n, 3))
    f /= np.linalg.norm(f, axis=1, keepdims=True)
    u = rng.normal(size=(n, 3))
    u -= np.sum(u * f, axis=1, keepdims=True) * f
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return f, u


def test_body_matrix_is_a_rotation_with_forward_left_up_columns() -> None:
    f, u = random_axes(np.random.default_rng(0), 50)
    R = body_matrix(f, u)
    assert np.allclose(np.einsum("nij,nik->njk", R, R), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(R), 1.0)
    assert np.allclose(R[:, :, 0], f) and np.allclose(R[:, :, 2], u)
    # nose north, up: the left wing points west
    assert np.allclose(body_matrix([0, 1, 0], [0, 0, 1])[:, 1], [-1, 0, 0])


def test_quaternion_round_trip_and_slerp() -> None:
    f, u = random_axes(np.random.default_rng(1), 200)
    R = body_matrix(f, u)
    q = matrix_to_quat(R)
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0)
    assert np.allclose(quat_to_matrix(q), R, atol=1e-12)
    # slerp from identity to 90 degrees about z: halfway is 45 degrees, ends are exact
    q0 = np.array([1.0, 0, 0, 0])
    q1 = np.array([np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])
    mid = quat_to_matrix(slerp(q0, q1, 0.5))
    assert np.allclose(mid[:2, 0], [np.cos(np.pi / 4), np.sin(np.pi / 4)])
    assert np.allclose(slerp(q0, q1, 0.0), q0) and np.allclose(slerp(q0, q1, 1.0), q1)
    # the short way round: -q1 is the same rotation
    assert np.allclose(quat_to_matrix(slerp(q0, -q1, 0.5)), mid)


def test_hermite_matches_end_points_and_velocities() -> None:
    p0, v0, p1, v1 = np.array([0.0, 0, 0]), np.array([100.0, 0, 0]), np.array([100.0, 50, 0]), np.array([0.0, 100, 0])
    assert np.allclose(hermite(p0, v0, p1, v1, 0.0), p0) and np.allclose(hermite(p0, v0, p1, v1, 1.0), p1)
    eps = 1e-6
    d0 = (hermite(p0, v0, p1, v1, eps) - p0) / eps
    assert np.allclose(d0, v0, atol=1e-3)


def test_euler_angles_follow_aerospace_conventions() -> None:
    assert np.allclose(euler_deg([0, 1, 0], [0, 0, 1]), [0, 0, 0])  # level, heading north
    assert np.allclose(euler_deg([1, 0, 0], [0, 0, 1]), [0, 0, 90])  # heading east
    s, c = np.sin(np.radians(30)), np.cos(np.radians(30))
    assert np.allclose(euler_deg([0, c, s], [0, -s, c]), [0, 30, 0])  # nose 30 deg up
    # heading north, banked 45 deg right (right wing, east, down): up axis leans east
    r = np.radians(45)
    assert np.allclose(euler_deg([0, 1, 0], [np.sin(r), 0, np.cos(r)]), [45, 0, 0])
    f, u = random_axes(np.random.default_rng(2), 100)
    ang = euler_deg(f, u)
    f2, u2 = axes_from_euler_deg(ang[:, 0], ang[:, 1], ang[:, 2])
    assert np.allclose(f2, f, atol=1e-9) and np.allclose(u2, u, atol=1e-9)


def test_track_interpolates_recorded_states_exactly_at_whole_seconds(chase_run: Path) -> None:
    view = load_run_view(chase_run)
    traj = view.trajectories[0]
    for jet, sl in (("ej", slice(0, 3)), ("rj", slice(19, 22))):
        track = JetTrack(traj.states, jet)
        t = np.arange(traj.length + 1, dtype=float)
        assert np.allclose(track.position(t), traj.states[:, sl], atol=1e-9)
        R = quat_to_matrix(track.quaternion(t))
        assert np.allclose(R[:, :, 0], traj.states[:, 12:15] if jet == "ej" else traj.states[:, 31:34], atol=1e-9)
    # between steps the path stays near the chord (no wild Hermite overshoot on plausible states)
    mid = traj.ej.position(np.arange(traj.length) + 0.5)
    chord = 0.5 * (traj.states[:-1, 0:3] + traj.states[1:, 0:3])
    step_len = np.linalg.norm(np.diff(traj.states[:, 0:3], axis=0), axis=1)
    assert np.all(np.linalg.norm(mid - chord, axis=1) < 0.2 * step_len)


def test_leaf_colours_are_stable_and_distinct() -> None:
    cols = [leaf_color(i) for i in range(1, 21)]
    assert len(set(cols)) == 20
    assert leaf_color(3) == leaf_color(3) and leaf_color(0) == (90, 90, 90)
    assert np.array_equal(leaf_colors(np.array([[1, 2], [3, 1]]))[0, 0], leaf_color(1))
    assert len({leaf_color(i) for i in range(21, 60)}) == 39  # beyond the palette: still distinct
    low, high = return_colors(np.array([-10.0, 10.0]), -10.0, 10.0)
    assert low[0] > low[2] and high[2] > high[0]  # red for poor, blue for good


def test_glb_lines_round_trip() -> None:
    rng = np.random.default_rng(4)
    pts = rng.normal(size=(37, 2, 3)).astype(np.float32)
    cols = rng.integers(0, 256, (37, 3)).astype(np.uint8)
    data = line_segments_glb(pts, cols)
    assert data[:4] == b"glTF" and len(data) % 4 == 0
    p2, c2 = read_line_segments_glb(data)
    assert np.array_equal(p2, pts)
    assert np.allclose(c2, srgb_to_linear(np.repeat(cols[:, None], 2, axis=1)))
    with pytest.raises(ValueError):
        line_segments_glb(np.zeros((0, 2, 3)), np.zeros((0, 3)))


def test_jet_mesh_is_closed_and_life_size() -> None:
    mesh = jet_mesh()
    lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    assert np.isclose(hi[0] - lo[0], 15.0, atol=0.1) and 8.0 < hi[1] - lo[1] < 11.0  # length, span
    edges = np.sort(np.concatenate([mesh.faces[:, [0, 1]], mesh.faces[:, [1, 2]], mesh.faces[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert np.all(counts == 2)  # every edge shared by two triangles: closed parts
    n = mesh.vertex_normals()
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-5)
    # the shipped file is what the generator script writes
    res = subprocess.run([sys.executable, str(ROOT / "scripts" / "make_jet_mesh.py"), "--check"],
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr
    with pytest.raises(JetxError):
        parse_obj("v 0 0 0\nf 1 2 3\n")


def test_simplify_keeps_within_tolerance_and_leaf_boundaries(chase_run: Path) -> None:
    t = np.linspace(0, 2 * np.pi, 400)
    pts = np.stack([1000 * np.cos(t), 1000 * np.sin(t), 10 * t], axis=1)
    keep = simplify(pts, 5.0)
    assert keep[0] == 0 and keep[-1] == 399 and len(keep) < 60
    for a, b in zip(keep[:-1], keep[1:]):
        ab = pts[b] - pts[a]
        mid = pts[a + 1 : b]
        u = np.clip((mid - pts[a]) @ ab / (ab @ ab), 0, 1)
        assert np.all(np.linalg.norm(mid - (pts[a] + u[:, None] * ab), axis=1) <= 5.0 + 1e-9)
    view = load_run_view(chase_run)
    traj = next(tr for tr in view.trajectories if len(set(tr.leaves.tolist())) > 1)
    seg, step = simplified_segments(traj.ej, 4, traj.leaves)
    assert np.allclose(seg[1:, 0], seg[:-1, 1])  # one connected polyline
    # each leaf change of the trajectory starts a new segment at exactly that step's state
    for k in np.flatnonzero(np.diff(traj.leaves)) + 1:
        starts = seg[step == k, 0]
        assert np.any(np.all(np.isclose(starts * 1000.0, traj.states[k, 0:3], atol=0.05), axis=1))
    # a batch of all trajectories has one colour per segment and matches the leaf of its step
    batch = PathCache().batch(view.trajectories, "leaf", return_ranges(view))
    assert batch.ej_colors.shape == (len(batch.ej_points), 3)
    first = view.trajectories[0]
    s0, st0 = PathCache().ej(first, "leaf")
    assert np.array_equal(batch.ej_colors[: len(s0)], leaf_colors(first.leaves[st0]))


def test_grid_covers_the_flights(chase_run: Path) -> None:
    view = load_run_view(chase_run)
    ext = extent(view.trajectories)
    seg, cols, width, (cx, cy) = grid_segments(ext)
    assert width >= ext.size and width % 5 == 0
    assert seg[:, :, 0].min() <= ext.lo[0] and seg[:, :, 0].max() >= ext.hi[0]
    assert seg[:, :, 1].min() <= ext.lo[1] and seg[:, :, 1].max() >= ext.hi[1]
    assert np.all(seg[:, :, 2] == 0.0) and len(np.unique(cols, axis=0)) == 2  # cells and sections


def test_run_view_reads_without_writing_and_matches_the_tree(chase_run: Path) -> None:
    db = chase_run / "run.sqlite"
    before = hashlib.sha256(db.read_bytes()).hexdigest(), db.stat().st_mtime_ns
    view = load_run_view(chase_run)
    after = hashlib.sha256(db.read_bytes()).hexdigest(), db.stat().st_mtime_ns
    assert before == after
    assert view.update == 2 and view.tree is not None and view.leaf_source == "update 2"
    for traj in view.trajectories:
        assert np.array_equal(traj.leaves, view.tree.apply(traj.features))
        assert np.allclose(traj.predicted, view.tree.predict(traj.features))
    first = load_run_view(chase_run, update=1)
    assert first.n_leaves == 1 and all(np.all(t.leaves == 1) for t in first.trajectories)
    leaf = int(view.trajectories[0].leaves[0])
    sel = view.select(leaf=leaf)
    assert sel and all(t.visits(leaf) for t in sel)
    assert [t.id for t in view.select(episode_range=(2, 4))] == [2, 3, 4]
    rets = view.returns("oracle")
    lo = float(np.median(rets))
    assert all(t.oracle_return >= lo for t in view.select(return_range=(lo, float(rets.max()))))
    with pytest.raises(JetxError, match=r"trajectory 99 does not exist .*valid: 0\.\.11"):
        view.traj(99)
    with pytest.raises(JetxError, match=r"leaf 13 does not exist: valid leaves are 1\.\.7"):
        view.select(leaf=13)
    with pytest.raises(JetxError, match="no such run"):
        load_run_view(chase_run.parent / "missing")
    with pytest.raises(JetxError, match="update 5 does not exist"):
        load_run_view(chase_run, update=5)


def test_step_text_names_the_active_leaf_and_its_program_line(chase_run: Path) -> None:
    view = load_run_view(chase_run)
    traj = view.trajectories[0]
    text = TrajText(view, traj)
    for k in range(traj.length):
        info = text.at(k)
        assert info.leaf == traj.leaves[k]
        assert np.isclose(info.predicted, traj.predicted[k]) and np.isclose(info.oracle, traj.oracle_rewards[k])
        assert f"leaf {info.leaf}" in info.program[-1]
        # the program's if-lines are the leaf's path, in order
        assert [line.strip() for line in info.program[:-1]] == [f"if {c}:" for c in view.tree.rule(info.leaf)]
    marked = [line for line in text.program_with_marker(0) if line.startswith(">")]
    assert len(marked) == 1 and f"leaf {traj.leaves[0]}" in marked[0]
