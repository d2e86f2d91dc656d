"""The Bradley-Terry module (`jetx.trainer.reward.bradley_terry`), each function against brute force: the
likelihood against a plain loop, its numba twin against numpy, the temperature against a fine search over
beta, the graph's components against networkx."""

from __future__ import annotations

import math

import networkx as nx
import numpy as np
import pytest

from jetx.trainer.reward import bradley_terry as BT
from jetx.trainer.reward.kernels import bt_mean_nll, bt_pair_nll


def labelled_pairs(n: int, seed: int, spread: float = 8.0) -> tuple[np.ndarray, np.ndarray]:
    """Logits d and soft labels p (hard, ties and fractions)."""
    rng = np.random.default_rng(seed)
    d = rng.normal(0.0, spread, n)
    p = rng.choice([0.0, 1.0, 0.5, 0.25, 0.9], n)
    return d, p


def test_likelihood_equals_a_plain_loop():
    d, p = labelled_pairs(500, 0)
    plain = []
    for dk, pk in zip(d.tolist(), p.tolist()):
        # -log sigmoid(x) = log(1 + exp(-x)), fine in floats for |x| < 700 (|d| < 40 here)
        plain.append(pk * math.log1p(math.exp(-dk)) + (1.0 - pk) * math.log1p(math.exp(dk)))
    got = [BT.pair_nll(dk, pk) for dk, pk in zip(d.tolist(), p.tolist())]
    np.testing.assert_allclose(got, plain, rtol=1e-12, atol=1e-15)
    assert BT.mean_nll(d, p) == pytest.approx(sum(plain) / len(plain), rel=1e-12)
    # no overflow far out: -log sigmoid(-800) = 800, -log sigmoid(800) = exp(-800) (0 in floats)
    assert BT.pair_nll(800.0, 0.0) == 800.0 and BT.pair_nll(800.0, 1.0) == 0.0
    assert BT.mean_nll([-800.0], [1.0]) == 800.0


def test_numba_twin_equals_numpy_twin():
    for seed, spread in ((1, 3.0), (2, 40.0), (3, 400.0)):
        d, p = labelled_pairs(2000, seed, spread)
        assert abs(bt_mean_nll(d, p) - BT.mean_nll(d, p)) <= 1e-12 * max(1.0, BT.mean_nll(d, p))
        twin = np.array([bt_pair_nll(dk, pk) for dk, pk in zip(d, p)])
        plain = np.array([BT.pair_nll(dk, pk) for dk, pk in zip(d.tolist(), p.tolist())])
        np.testing.assert_array_equal(twin, plain)  # the same scalar code, compiled
    assert bt_mean_nll(np.zeros(0), np.zeros(0)) == 0.0


def brute_force_temperature(d: np.ndarray, p: np.ndarray, lo: float, hi: float) -> float:
    """The best of 40001 log-spaced betas on [lo, hi] by the log-likelihood written out (first of equals)."""
    betas = np.geomspace(lo, hi, 40001)
    ll = np.concatenate([np.sum(p * -np.logaddexp(0.0, -d / b[:, None]) + (1.0 - p) * -np.logaddexp(0.0, d / b[:, None]),
                                axis=1) for b in np.array_split(betas, 40)])
    return float(betas[int(np.argmax(ll))])


@pytest.mark.parametrize("beta", [0.7, 3.0, 12.0])
def test_temperature_is_the_maximum_likelihood_beta(beta):
    rng = np.random.default_rng(int(beta * 10))
    d = rng.normal(0.0, 5.0, 300)
    p = (rng.random(300) < 1.0 / (1.0 + np.exp(-d / beta))).astype(float)
    p[:20] = 0.5  # ties as soft labels
    lo, hi = 1e-3, 1e3
    fit = BT.fit_temperature(d, p, lo, hi)
    brute = brute_force_temperature(d, p, lo, hi)
    assert fit.limit == ""
    assert fit.beta == pytest.approx(brute, rel=1e-3)  # grid step 3.5e-4 in log beta
    assert BT.mean_nll(d / fit.beta, p) <= BT.mean_nll(d / brute, p) + 1e-12


def test_temperature_limits():
    # every label the verdict of its difference: likelihood maximal as beta -> 0, so the lower bound
    zero = BT.fit_temperature(np.array([3.0, -2.0, 0.0]), np.array([1.0, 0.0, 0.5]), 0.5, 50.0)
    assert zero.beta == 0.5 and zero.limit == "zero"
    # labels unrelated to the differences (all ties): maximal as beta -> infinity
    up = BT.fit_temperature(np.array([3.0, -2.0, 1.0]), np.full(3, 0.5), 0.5, 50.0)
    assert up.limit == "infinity" and up.beta == pytest.approx(50.0, rel=2e-3)
    assert brute_force_temperature(np.array([3.0, -2.0, 1.0]), np.full(3, 0.5), 0.5, 50.0) == 50.0
    # the likelihood does not depend on beta
    assert BT.fit_temperature(np.zeros(4), np.array([1.0, 0.0, 0.5, 1.0]), 0.5, 50.0).beta is None
    assert BT.fit_temperature(np.zeros(0), np.zeros(0), 0.5, 50.0).beta is None
    with pytest.raises(ValueError):
        BT.fit_temperature(np.ones(2), np.ones(2), 2.0, 1.0)


@pytest.mark.parametrize("seed", range(5))
def test_components_equal_networkx(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 40))
    k = int(rng.integers(0, 2 * n))
    a, b = rng.integers(0, n, k), rng.integers(0, n, k)
    graph = nx.Graph()
    graph.add_nodes_from(range(n))
    graph.add_edges_from(zip(a.tolist(), b.tolist()))
    comps = sorted(nx.connected_components(graph), key=min)  # numbered by smallest node
    want = np.empty(n, dtype=np.int64)
    for label, comp in enumerate(comps):
        want[list(comp)] = label
    np.testing.assert_array_equal(BT.component_labels(n, a, b), want)
    assert BT.n_components(n, a, b) == nx.number_connected_components(graph)
    # the incidence CSR: every preference under both its ends, a-ends first
    ptr, idx = BT.incidence(a, b, n)
    for i in range(n):
        want_i = [j for j in range(k) if a[j] == i] + [j for j in range(k) if b[j] == i]
        assert idx[ptr[i]: ptr[i + 1]].tolist() == want_i
    assert BT.n_components(0, np.zeros(0, int), np.zeros(0, int)) == 0
