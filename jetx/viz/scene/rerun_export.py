"""`jetx replay --out X.rrd` / `--spawn`: Rerun recordings of trajectories, coloured by reward-tree leaf.

Units: metres in the states' local ENU frame (x east, y north, z up; Rerun's RIGHT_HAND_Z_UP), time on the
`time` timeline in seconds from the start of each trajectory (all trajectories start at 0, so several
replay side by side). Jets are drawn `JET_SCALE` times life size so they stay visible over km-long paths.

Entities of trajectory N (all under `traj/N`):

    traj/N/ej, traj/N/rj            Mesh3D (static) + Transform3D at RATE_HZ: the posed jets
    traj/N/paths/ej                 LineStrips3D (static): EJ's path, one strip per leaf segment, leaf colour
    traj/N/paths/rj                 LineStrips3D (static): RJ's path (grey)
    traj/N/paths/ej_steps           Points3D (static): EJ at each 1 s state, coloured by leaf, labelled
                                    with the leaf and its reward (a linear leaf's formula)
    traj/N/reward/predicted         Scalars at t = 0..T-1: predicted reward of transition t
    traj/N/reward/oracle            Scalars: oracle reward of transition t
    traj/N/leaf                     Scalars: leaf id of transition t
    traj/N/features/<name>          Scalars: each feature the tree splits on or has a slope on
    traj/N/program                  TextLog at each segment start: the nested-program line (jetx explain)
    traj/N/story                    TextDocument (static): the whole story
    ground/runway                   Boxes3D (static, Land only)
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from jetx.errors import JetxError
from jetx.explain.terms import formula_text, slope_features
from jetx.viz.scene.mesh import jet_mesh
from jetx.viz.colors import leaf_color, leaf_colors
from jetx.viz.scene.paths import RUNWAY_LENGTH_M, RUNWAY_THRESHOLD_Y_M, RUNWAY_WIDTH_M
from jetx.viz.scene.run_view import RunView, TrajView
from jetx.viz.scene.step_text import TrajText

RATE_HZ = 10.0  # pose samples per second (Rerun shows the latest sample; it does not interpolate)
JET_SCALE = 10.0
TIMELINE = "time"
EJ_RGB = (30, 90, 200)
RJ_RGB = (200, 50, 40)


def _xyzw(wxyz: np.ndarray) -> np.ndarray:
    return np.concatenate([wxyz[..., 1:], wxyz[..., :1]], axis=-1)


def log_trajectory(rec: "object", run: RunView, traj: TrajView, rate_hz: float = RATE_HZ, index: int = 0) -> None:
    """Log one trajectory's entities (see the module docstring) to recording stream `rec`.

    `index` (the trajectory's position in the recording) picks its colour in the time-series views.
    """
    import rerun as rr

    base = f"traj/{traj.id}"
    mesh = jet_mesh()
    normals = mesh.vertex_normals()
    for jet, rgb in (("ej", EJ_RGB), ("rj", RJ_RGB)):
        rec.log(f"{base}/{jet}", rr.Mesh3D(vertex_positions=mesh.vertices * JET_SCALE,
                                           triangle_indices=mesh.faces, vertex_normals=normals,
                                           albedo_factor=rgb), static=True)
    T = traj.length
    leaves = traj.leaves if T else np.zeros(0, np.int64)
    # Paths: one strip per run of equal leaf, each strip overlapping the next by one point.
    dense, step = traj.ej.dense_path(8)
    strips, colours = [], []
    if T:
        key = leaves[step]
        cuts = np.flatnonzero(np.diff(key[:-1])) + 1
        for s0, e0 in zip(np.r_[0, cuts], np.r_[cuts, len(dense) - 1]):
            strips.append(dense[s0 : e0 + 1])
            colours.append(leaf_colors(np.array([key[s0]]))[0])
    if strips:
        rec.log(f"{base}/paths/ej", rr.LineStrips3D(strips, colors=np.array(colours), radii=rr.Radius.ui_points(2.0)),
                static=True)
    rdense, _ = traj.rj.dense_path(4)
    rec.log(f"{base}/paths/rj", rr.LineStrips3D([rdense], colors=[(150, 150, 150)], radii=rr.Radius.ui_points(1.0)),
            static=True)
    step_leaf = np.r_[leaves, leaves[-1:]] if T else np.zeros(1, np.int64)
    formulas = {int(l): formula_text(run.tree, int(l)) for l in np.unique(step_leaf) if run.tree is not None and l > 0}
    labels = [f"t={k} leaf {int(l)}" + (f": reward {formulas[int(l)]}" if int(l) in formulas else "")
              for k, l in enumerate(step_leaf)]
    rec.log(f"{base}/paths/ej_steps", rr.Points3D(traj.states[:, 0:3], colors=leaf_colors(step_leaf),
                                                  radii=rr.Radius.ui_points(4.0), labels=labels, show_labels=False),
            static=True)
    # Styling of the time series (static): one hue per trajectory, predicted solid, oracle lighter.
    hue = np.array(leaf_color(index + 1), dtype=np.float64)
    light = tuple(int(c) for c in 0.45 * hue + 0.55 * 255)
    rec.log(f"{base}/reward/predicted", rr.SeriesLines(colors=[tuple(int(c) for c in hue)], widths=[2.0],
                                                       names=[f"{traj.id} predicted"]), static=True)
    rec.log(f"{base}/reward/oracle", rr.SeriesLines(colors=[light], widths=[2.0], names=[f"{traj.id} oracle"]),
            static=True)
    rec.log(f"{base}/leaf", rr.SeriesPoints(colors=[tuple(int(c) for c in hue)], names=[f"{traj.id} leaf"]),
            static=True)

    # Poses, sampled at rate_hz over [0, T].
    times = np.arange(0.0, T + 1e-9, 1.0 / rate_hz) if T else np.zeros(1)
    for jet, track in (("ej", traj.ej), ("rj", traj.rj)):
        pos = track.position(times)
        quat = _xyzw(track.quaternion(times))
        rec.send_columns(
            f"{base}/{jet}",
            indexes=[rr.TimeColumn(TIMELINE, duration=times)],
            columns=rr.Transform3D.columns(translation=pos, quaternion=quat),
        )
    # Per-transition series at t = 0..T-1 (transition t spans [t, t + 1) s).
    if T:
        t_steps = np.arange(T, dtype=np.float64)
        idx = [rr.TimeColumn(TIMELINE, duration=t_steps)]
        series = {"reward/oracle": traj.oracle_rewards, "leaf": leaves.astype(np.float64)}
        if run.tree is not None:
            series["reward/predicted"] = traj.predicted
            for name in dict.fromkeys(run.tree.used_features() + slope_features(run.tree)):
                series[f"features/{name}"] = traj.features[:, run.tree.feature_names.index(name)]
        for path, values in series.items():
            rec.send_columns(f"{base}/{path}", indexes=idx, columns=rr.Scalars.columns(scalars=values))
    text = TrajText(run, traj)
    if text.story is not None:
        for k, seg in enumerate(text.story.segments):
            rec.set_time(TIMELINE, duration=float(seg.t_start))
            rec.log(f"{base}/program", rr.TextLog("\n".join(text.segment_program(k)), level="INFO"))
        rec.log(f"{base}/story", rr.TextDocument(text.story.to_markdown(), media_type=rr.MediaType.MARKDOWN),
                static=True)
        rec.reset_time()


def _blueprint(traj_ids: Sequence[int]) -> "object":
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(name="flight (m)", origin="/"),
            # Entity filters take no wildcards inside a path, so every trajectory is listed.
            rrb.Vertical(
                rrb.TimeSeriesView(name="reward", origin="/traj", contents=[f"/traj/{i}/reward/**" for i in traj_ids]),
                rrb.TimeSeriesView(name="leaf", origin="/traj", contents=[f"/traj/{i}/leaf" for i in traj_ids]),
                rrb.TimeSeriesView(name="tree features", origin="/traj",
                                   contents=[f"/traj/{i}/features/**" for i in traj_ids]),
                rrb.TextLogView(name="nested program", origin="/traj", contents=[f"/traj/{i}/program" for i in traj_ids]),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=False,
    )


def write_rrd(run: RunView, traj_ids: Sequence[int], out: str | Path | None = None, spawn: bool = False,
              rate_hz: float = RATE_HZ) -> Path | None:
    """Record trajectories `traj_ids` of `run` to `out` (.rrd) and/or a spawned Rerun viewer.

    Returns the written path (None when only spawning). JetxError for a missing trajectory, no
    destination, or an unwritable file.
    """
    import rerun as rr

    if out is None and not spawn:
        raise JetxError("replay needs --out FILE.rrd, --spawn, or both")
    trajs = [run.traj(i) for i in traj_ids]
    if not trajs:
        raise JetxError("replay needs at least one --traj")
    rec = rr.RecordingStream("jetx", recording_id=f"jetx-{run.run_dir.name}-{'-'.join(map(str, traj_ids))}")
    blueprint = _blueprint([t.id for t in trajs])
    path = None if out is None else Path(out)
    if path is not None:
        if not path.parent.exists():
            raise JetxError(f"{path}: folder {path.parent} does not exist")
    try:
        if spawn:
            rec.spawn(default_blueprint=blueprint)
            if path is not None:  # both: keep the viewer connection and add a file sink
                rec.set_sinks(rr.GrpcSink(), rr.FileSink(str(path)), default_blueprint=blueprint)
        else:
            rec.save(str(path), default_blueprint=blueprint)
    except (OSError, RuntimeError) as exc:
        raise JetxError(f"cannot start the Rerun recording ({exc})") from None
    rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    if run.task == "land":
        yc = RUNWAY_THRESHOLD_Y_M + 0.5 * RUNWAY_LENGTH_M
        rec.log("ground/runway", rr.Boxes3D(centers=[(0.0, yc, 0.0)],
                                           half_sizes=[(0.5 * RUNWAY_WIDTH_M, 0.5 * RUNWAY_LENGTH_M, 0.5)],
                                           colors=[(60, 60, 64)], fill_mode="solid", labels=["runway"]),
                static=True)
    for k, t in enumerate(trajs):
        log_trajectory(rec, run, t, rate_hz=rate_hz, index=k)
    try:
        rec.flush(timeout_sec=30.0)
    except RuntimeError as exc:  # e.g. the spawned viewer could not open a window (no display)
        detail = str(exc).splitlines()[0]
        raise JetxError(f"the Rerun viewer did not take the recording ({detail}); "
                        "write a file with --out FILE.rrd and open it with `rerun FILE.rrd`") from None
    finally:
        rec.disconnect()
    return path
