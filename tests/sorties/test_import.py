"""Recorded sorties in: flights jetx flew, exported (by jetx's own writer and by an independent exporter),
imported again, must give the flights' own features; the toolkit's readers take the table as is."""

from __future__ import annotations

import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import kendalltau

from jetx.errors import JetxError
from jetx.sorties.acmi import parse_text
from jetx.sorties.episodes import Runway, sorties
from jetx.sorties.tables import import_sorties
from jetx.trainer.flight.features import FEATURE_INDEX, FEATURE_NAMES
from jetx.trainer.reward.tabular import fit_files, load_trajectories, score_rows, write_rows

sys.path.insert(0, str(Path(__file__).parent))
from exporter import export, path  # noqa: E402

GEOMETRIC = ("dist", "alt", "alt_error", "dist_hor", "pitch_error", "abs_roll", "roll_error", "hdg_error",
             "fwd_error", "up_error", "right_error", "los_error", "abs_lr_offset")
NO_THRUST = [n for n in FEATURE_NAMES if n not in ("thrust", "delta_thrust")]


def _pooled(flights, imported):
    own = np.concatenate([f.features[: s.steps] for f, s in zip(flights, imported)])
    got = np.concatenate([s.features for s in imported])
    return own, got


def _check_fidelity(own: np.ndarray, got: np.ndarray) -> None:
    for name in GEOMETRIC:
        j = FEATURE_INDEX[name]
        span = own[:, j].max() - own[:, j].min()
        assert np.abs(got[:, j] - own[:, j]).max() <= 0.01 * span, name
    j = FEATURE_INDEX["speed"]
    assert np.abs(got[:, j] / own[:, j] - 1).max() <= 0.02
    j = FEATURE_INDEX["g_force"]
    assert np.corrcoef(got[:, j], own[:, j])[0, 1] >= 0.8


def test_independent_exporter_reproduces_the_flights_features(chase_flights):
    text = export(chase_flights, np.random.default_rng(1), same_pilots=True)
    found = sorties(parse_text(text, "dcs.txt.acmi"), "chase", "viper1", "LEAD1")
    assert len(found) == len(chase_flights)
    assert [s.steps for s in found] == [f.length for f in chase_flights]
    assert all(s.thrust_known and s.end_reason == "removed" for s in found)
    _check_fidelity(*_pooled(chase_flights, found))


def test_jetx_own_acmi_round_trip(chase_flights):
    from jetx.viz.scene.acmi import acmi_text
    from jetx.viz.scene.run_view import RunView, TrajView

    views = [TrajView(i, None, "chase", f.states, f.features, f.oracle_rewards, np.zeros(f.length, int),
                      np.full(f.length, np.nan), f.end_reason) for i, f in enumerate(chase_flights[:4])]
    text = acmi_text(RunView(Path("run"), "chase", {}, views, None, None, "none"), views)
    rec = parse_text(text, "jetx.acmi")
    found = [sorties(rec, "chase", f"EJ {i}", f"RJ {i}")[0] for i in range(4)]
    own, got = _pooled(chase_flights[:4], found)
    for name in GEOMETRIC:
        j = FEATURE_INDEX[name]
        assert np.abs(got[:, j] - own[:, j]).max() <= 0.01 * (own[:, j].max() - own[:, j].min()), name
    assert np.abs(got[:, FEATURE_INDEX["speed"]] / own[:, FEATURE_INDEX["speed"]] - 1).max() <= 0.02
    assert np.isnan(got[:, FEATURE_INDEX["thrust"]]).all()  # jetx's writer has no Throttle


def test_tree_fitted_on_flights_ranks_recordings_alike(chase_flights, tmp_path):
    own = np.concatenate([f.features for f in chase_flights])
    traj = np.repeat(np.arange(len(chase_flights)), [f.length for f in chase_flights])
    cols = {"traj": traj, "t": np.concatenate([np.arange(f.length) for f in chase_flights])}
    cols.update({n: own[:, i] for i, n in enumerate(FEATURE_NAMES)})
    write_rows(cols, tmp_path / "flights.csv")
    ret = np.array([f.oracle_return for f in chase_flights])
    pairs = [(a, b) for a in range(len(ret)) for b in range(a + 1, len(ret))]
    write_rows({"a": np.array([p[0] for p in pairs]), "b": np.array([p[1] for p in pairs]),
                "p": np.array([float(ret[a] > ret[b]) for a, b in pairs])}, tmp_path / "prefs.csv")
    tree = fit_files(tmp_path / "flights.csv", tmp_path / "prefs.csv", "paper", features=",".join(NO_THRUST)).tree
    src = tmp_path / "sorties.txt.acmi"
    src.write_text(export(chase_flights, np.random.default_rng(2), same_pilots=True), encoding="utf-8")
    result = import_sorties([src], "chase", "Viper1", "Lead1")
    write_rows(result.features_table(), tmp_path / "imported.csv")
    flown = score_rows(tree, load_trajectories(tmp_path / "flights.csv", tree.feature_names))["return"]
    recorded = score_rows(tree, load_trajectories(tmp_path / "imported.csv", tree.feature_names))["return"]
    assert kendalltau(flown, recorded).statistic >= 0.92


def test_zip_form_gives_the_same_table(chase_flights, tmp_path):
    text = export(chase_flights[:3], np.random.default_rng(3), same_pilots=True)
    plain = tmp_path / "s.txt.acmi"
    plain.write_text(text, encoding="utf-8")
    zipped = tmp_path / "s.zip.acmi"
    with zipfile.ZipFile(zipped, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("s.txt.acmi", text)
    a = import_sorties([plain], "chase", "viper1", "lead1").features_table()
    b = import_sorties([zipped], "chase", "viper1", "lead1").features_table()
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])


def test_land_against_a_runway(land_flights):
    flights = land_flights[:3]
    assert len(flights) == 3 and any(f.end_reason == "passed_touchdown" for f in flights)
    text = export(flights, np.random.default_rng(4), origin=(42.3, 41.6))
    rec = parse_text(text, "land.txt.acmi")
    for k, f in enumerate(flights):
        found = sorties(rec, "land", f"Viper1-{k}", Runway(42.3, 41.6, 0.0, 0.0))
        assert found
        s = found[0]
        n = min(s.steps, f.info["flown_steps"])
        for name in ("dist", "alt", "dist_hor", "abs_lr_offset", "fwd_error", "los_error"):
            j = FEATURE_INDEX[name]
            span = f.features[:, j].max() - f.features[:, j].min()
            assert np.abs(s.features[:n, j] - f.features[:n, j]).max() <= 0.01 * max(span, 1e-9), name
        if f.end_reason == "passed_touchdown":
            assert s.end_reason == "passed_touchdown" and s.steps == f.length


def test_state_log_csv(chase_flights, tmp_path):
    import pymap3d

    f = chase_flights[0]
    times = np.arange(0.0, f.length + 1e-9, 0.1)
    rows = {k: [] for k in ("time", "id", "latitude", "longitude", "altitude", "roll", "pitch", "yaw", "pilot")}
    for jet, who in enumerate(("ego", "lead")):
        pos, rpy = path(f.states, jet, times)
        lat, lon, alt = pymap3d.enu2geodetic(pos[:, 0], pos[:, 1], pos[:, 2], 50.0, 8.0, 0.0)
        rows["time"] += times.tolist()
        rows["id"] += [jet + 1] * len(times)
        rows["latitude"] += lat.tolist()
        rows["longitude"] += lon.tolist()
        rows["altitude"] += alt.tolist()
        rows["roll"] += rpy[:, 0].tolist()
        rows["pitch"] += rpy[:, 1].tolist()
        rows["yaw"] += rpy[:, 2].tolist()
        rows["pilot"] += [who] * len(times)
    write_rows({k: np.asarray(v) for k, v in rows.items()}, tmp_path / "log.csv")
    s = import_sorties([tmp_path / "log.csv"], "chase", "ego", "lead").sorties[0]
    j = FEATURE_INDEX["dist"]
    assert np.abs(s.features[:, j] - f.features[:, j]).max() <= 0.01 * np.ptp(f.features[:, j])


def test_noisy_recording_is_smoothed_by_a_wider_window(chase_flights):
    text = export(chase_flights[:6], np.random.default_rng(5), same_pilots=True, noise_m=0.3)
    rec = parse_text(text, "noisy")
    j = FEATURE_INDEX["g_force"]
    own = np.concatenate([f.features[:, j] for f in chase_flights[:6]])

    def corr(window: float) -> float:
        got = np.concatenate([s.features[:, j] for s in sorties(rec, "chase", "viper1", "lead1", window_s=window)])
        return float(np.corrcoef(got, own)[0, 1])

    assert corr(1.0) > corr(0.3)


def test_selector_errors_list_candidates(chase_flights):
    rec = parse_text(export(chase_flights[:2], np.random.default_rng(6)), "two.acmi")
    with pytest.raises(JetxError, match="ambiguous.*Viper1-0.*Lead1-0"):
        sorties(rec, "chase", "F-16C_50", "lead 0")
    with pytest.raises(JetxError, match="no object matches --reference 'ghost'.*KC-135"):
        sorties(rec, "chase", "viper1-0", "ghost")
    with pytest.raises(JetxError, match="both select"):
        sorties(rec, "chase", "viper1-0", "Viper 0")
