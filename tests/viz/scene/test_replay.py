"""Rerun recordings and Tacview ACMI files of trajectories: written, read back, compared with the states."""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

from jetx.cli import main
from jetx.errors import JetxError
from jetx.viz.scene.acmi import Reference, enu_to_geodetic, geodetic_to_enu, read_acmi, write_acmi
from jetx.viz.scene.geometry import axes_from_euler_deg
from jetx.viz.scene.replay import replay
from jetx.viz.scene.run_view import load_run_view
from jetx.viz.scene.sample_run import make_sample_run


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("replays")
    return {task: make_sample_run(base / task, task=task, n_trajectories=6, seed=5) for task in ("chase", "land")}


def read_rrd(path: Path) -> dict[str, list]:
    """entity path -> list of (is_static, record batch) of every chunk."""
    from rerun.chunk import RrdReader

    out: dict[str, list] = defaultdict(list)
    for chunk in RrdReader(path).stream():
        out[chunk.entity_path].append((chunk.is_static, chunk.to_record_batch()))
    return out


def column(chunks: list, name: str) -> list:
    vals = []
    for _, batch in chunks:
        if name in batch.schema.names:
            vals += batch.column(name).to_pylist()
    return vals


def test_rrd_has_the_entities_time_range_and_values(runs: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "replay.rrd"
    assert replay(runs["chase"], [3, 1], out) == out
    ents = read_rrd(out)
    view = load_run_view(runs["chase"])
    used = view.tree.used_features()
    for tid in (3, 1):
        traj = view.traj(tid)
        base = f"/traj/{tid}"
        for sub in ["ej", "rj", "paths/ej", "paths/rj", "paths/ej_steps", "reward/predicted", "reward/oracle",
                    "leaf", "program", "story"] + [f"features/{n}" for n in used]:
            assert f"{base}/{sub}" in ents, f"{base}/{sub} missing"
        # poses on the time axis cover 0..T seconds, rewards 0..T-1 (transition t spans [t, t+1))
        pose_t = np.array(column(ents[f"{base}/ej"], "time"), dtype="timedelta64[ns]").astype(np.int64) / 1e9
        assert np.isclose(pose_t.min(), 0.0) and np.isclose(pose_t.max(), traj.length)
        rew_t = np.array(column(ents[f"{base}/reward/predicted"], "time"), dtype="timedelta64[ns]").astype(np.int64) / 1e9
        assert np.allclose(np.sort(rew_t), np.arange(traj.length))
        pred = np.concatenate(column(ents[f"{base}/reward/predicted"], "Scalars:scalars"))
        assert np.allclose(pred, traj.predicted)
        leaves = np.concatenate(column(ents[f"{base}/leaf"], "Scalars:scalars"))
        assert np.array_equal(leaves.astype(int), traj.leaves)
        trans = np.array([v for v in column(ents[f"{base}/ej"], "Transform3D:translation") if v is not None])
        assert np.allclose(trans[0], traj.states[0, 0:3], atol=1e-3)
        assert any(st for st, _ in ents[f"{base}/ej"])  # the mesh is static
    assert "/ground/runway" not in ents  # Chase has no runway
    from rerun.chunk import RrdReader

    assert len(RrdReader(out).blueprints()) == 1  # the default layout travels with the file


def test_land_rrd_has_a_runway(runs: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "land.rrd"
    replay(runs["land"], [0], out)
    assert "/ground/runway" in read_rrd(out)


def test_acmi_parses_back_to_the_same_positions_and_attitudes(runs: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "sortie.acmi"
    ref = Reference(lat=47.5, lon=-122.3, alt=120.0)
    replay(runs["chase"], [2, 4], out, ref=ref)
    acmi = read_acmi(out)
    assert acmi.header == {"FileType": "text/acmi/tacview", "FileVersion": "2.2"}
    assert float(acmi.globals["ReferenceLatitude"]) == 47.5 and float(acmi.globals["ReferenceLongitude"]) == -122.3
    view = load_run_view(runs["chase"])
    assert sorted(acmi.objects) == ["101", "102", "201", "202"]
    for k, tid in enumerate((2, 4)):
        traj = view.traj(tid)
        for jet, oid, sl, fs, us in (("EJ", f"{k + 1}01", slice(0, 3), slice(12, 15), slice(15, 18)),
                                     ("RJ", f"{k + 1}02", slice(19, 22), slice(31, 34), slice(34, 37))):
            obj = acmi.objects[oid]
            assert obj.props["Pilot"] == f"{jet} {tid}" and obj.props["Type"] == "Air+FixedWing"
            times = np.array(obj.times)
            tr = np.array(obj.transforms)
            whole = np.isclose(times, np.round(times))
            assert np.array_equal(times[whole], np.arange(traj.length + 1))
            lla = tr[whole][:, [1, 0, 2]]
            xyz = geodetic_to_enu(lla, ref)
            # 7 decimals of a degree: about 1 cm; altitudes to 1 cm
            assert np.allclose(xyz, traj.states[:, sl], atol=0.02)
            assert np.allclose(tr[whole][:, 6:8], traj.states[:, sl][:, :2], atol=0.006)  # U, V
            f, u = axes_from_euler_deg(tr[whole][:, 3], tr[whole][:, 4], tr[whole][:, 5])
            assert np.allclose(f, traj.states[:, fs], atol=2e-3) and np.allclose(u, traj.states[:, us], atol=2e-3)
            assert np.allclose(tr[:, 5], tr[:, 8])  # Heading = Yaw
        ej = acmi.objects[f"{k + 1}01"]
        leaves = [int(e["Leaf"]) for e in ej.extra if "Leaf" in e]
        assert leaves == traj.leaves.tolist()
        changes = 1 + int(np.sum(np.diff(traj.leaves) != 0))
        assert sum(1 for _, ev in acmi.events if ev.startswith(f"Message|{k + 1}01|")) == changes


def test_flat_earth_conversion() -> None:
    ref = Reference(54.0, 3.0, 0.0)
    lla = enu_to_geodetic(np.array([[0.0, 1000.0, 500.0], [1000.0, 0.0, 0.0]]), ref)
    # one degree of latitude at 54 N is about 111.29 km, of longitude 65.6 km
    assert math.isclose((lla[0, 0] - 54.0) * 111_290.0, 1000.0, rel_tol=2e-3)
    assert math.isclose((lla[1, 1] - 3.0) * 111_320.0 * math.cos(math.radians(54.0)), 1000.0, rel_tol=3e-3)
    assert lla[0, 2] == 500.0
    pts = np.random.default_rng(0).uniform(-8000, 8000, (50, 3))
    assert np.allclose(geodetic_to_enu(enu_to_geodetic(pts, ref), ref), pts, atol=1e-6)
    with pytest.raises(JetxError):
        Reference(95.0, 0.0)


def test_replay_errors_are_one_line(runs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    cases = [
        (["replay", str(runs["chase"]), "--traj", "99", "--out", str(tmp_path / "a.rrd")], "trajectory 99 does not exist"),
        (["replay", str(runs["chase"]), "--traj", "1", "--out", str(tmp_path / "a.txt")], "unknown replay format"),
        (["replay", str(tmp_path / "nope"), "--traj", "1", "--out", str(tmp_path / "a.rrd")], "no such run"),
        (["replay", str(runs["chase"]), "--traj", "1"], "needs --out"),
        (["replay", str(runs["chase"]), "--traj", "1", "--out", str(tmp_path / "x" / "a.acmi")], "does not exist"),
        (["replay", str(runs["chase"]), "--traj", "1", "--out", str(tmp_path / "a.acmi"), "--spawn"], "--spawn opens Rerun"),
        (["replay", str(runs["chase"]), "--traj", "1", "--out", str(tmp_path / "a.acmi"), "--update", "7"],
         "update 7 does not exist"),
    ]
    acmi = ["replay", str(runs["chase"]), "--traj", "1", "--out", str(tmp_path / "a.acmi")]
    for value in ("inf", "-inf", "nan", "1e300", "-20000"):  # non-finite or absurd numbers: refused, nothing written
        cases.append((acmi + ["--ref-alt", value], "--ref-alt must be a ground altitude in -1000..10000 m"))
    for option in ("--ref-lat", "--ref-lon"):
        cases += [(acmi + [option, v], "reference point") for v in ("nan", "inf", "-1e308")]
    cases += [(acmi + ["--rate", v], "--rate must be a number of pose samples per second in 0.01..1000")
              for v in ("nan", "inf", "0", "1e-300", "-5", "1001")]
    cases += [(acmi[:3] + [v] + acmi[4:], "Invalid value for '--traj'") for v in ("-1", str(2**63), str(2**70))]
    for argv, message in cases:
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2
        err = capsys.readouterr().err.strip()
        assert message in err and "\n" not in err and err.startswith("error: "), err
        assert not (tmp_path / "a.acmi").exists() and not (tmp_path / "a.rrd").exists()
    with pytest.raises(SystemExit) as exc:
        main(["replay", str(runs["chase"]), "--traj", "1", "--out", str(tmp_path / "ok.acmi"), "--rate", "2"])
    assert exc.value.code == 0
    acmi = read_acmi(tmp_path / "ok.acmi")
    traj = load_run_view(runs["chase"]).traj(1)
    assert len(acmi.objects["101"].times) == 2 * traj.length + 1
    assert "wrote" in capsys.readouterr().out


def test_write_acmi_direct_api_and_runway_free_rj(runs: dict[str, Path], tmp_path: Path) -> None:
    view = load_run_view(runs["land"])
    path = write_acmi(view, [0], tmp_path / "land.acmi")
    acmi = read_acmi(path)
    rj = np.array(acmi.objects["102"].transforms)
    assert np.allclose(rj[:, 6:8], 0.0, atol=0.01) and np.allclose(rj[:, 2], 0.0, atol=0.01)  # RJ at touchdown


def test_acmi_and_rerun_texts_give_a_linear_leafs_formula(runs: dict[str, Path], tmp_path: Path) -> None:
    import dataclasses

    from jetx.trainer.reward.tree import LinearLeaves, RewardTree
    from jetx.viz.scene.step_text import TrajText

    view = load_run_view(runs["chase"])
    t = view.tree
    lin = LinearLeaves.constant(t.n_nodes)
    j = t.feature_names.index("abs_roll")
    for node in np.flatnonzero(t.feature < 0):
        lin.feature[node, 0], lin.slope[node, 0], lin.low[node, 0], lin.high[node, 0] = j, -0.25, 0.0, 1.5
    tree = RewardTree(t.feature_names, t.feature, t.threshold, t.left, t.right, t.value, linear=lin)
    view = dataclasses.replace(view, tree=tree)
    acmi = read_acmi(write_acmi(view, [2], tmp_path / "linear.acmi"))
    messages = [ev for _, ev in acmi.events if ev.startswith("Message|101|")]
    assert messages and all("x abs_roll  (abs_roll 0..1.5 rad)" in m for m in messages)
    info = TrajText(view, view.traj(2)).at(0)
    assert info.formula == tree.leaf_formula(info.leaf) + "  (abs_roll 0..1.5 rad)"
    assert "abs_roll 0..1.5 rad" in "\n".join(info.program)  # the nested-program line (Rerun's TextLog)
