"""The 0-1 criterion (the paper's): split search minimising the 0-1 loss, and 0-1 pruning.

**Split** (paper eq. split_criterion): the split (leaf, feature, threshold) minimising the 0-1 loss of
the enlarged tree over the strict preferences; growth stops when no split lowers it. **Pruning loss**:
the fraction of strict preferences the tree gets wrong. Both count through the one 0-1 rule
(`jetx.trainer.reward.criteria.base.is_wrong`), compiled inline into the kernels below.

Why the search is exact and fast: splitting leaf l at threshold c changes only the returns of the
trajectories visiting l, each linearly in its timestep counts on the two sides
(``G_i' = base_i + c_i r_R + cL_i (r_L - r_R)``). For each feature the leaf's timesteps are swept once in
sorted order, updating the two child rewards by running sums; windows of thresholds are classified by
interval arithmetic (branch-and-bound), so only undecided preferences are evaluated per threshold. A
leaf's best split is cached until a split changes a return one of its touching preferences depends on,
and leaves whose untouchable wrong count already rules them out are skipped. numba, single-threaded:
see `jetx.trainer.reward.kernels` for why.

Kernel conventions (all arrays int64 / float64):
    Xt[f, s]        feature f of timestep s (feature-major, so a sweep reads contiguous memory)
    order[f, :]     a permutation of timesteps in which every leaf owns one contiguous segment
                    [seg_start[node], seg_end[node]) and is sorted by Xt[f] within it
    step_traj[s]    compact trajectory index 0..N-1 of timestep s
    y[s]            per-timestep target g_i / T_i (a leaf's reward is the mean of y over its timesteps)
    G[i]            current predicted return of trajectory i
    pa, pb, sgn     the strict (non-tie) preferences: trajectory indices and +1 when pa is preferred,
                    -1 when pb is; preference k is wrong iff is_wrong(sgn[k] * (G[pa] - G[pb]), tol)
    tp_ptr, tp_idx  CSR list of the strict preferences of each trajectory (tp_idx[tp_ptr[i]:tp_ptr[i+1]])
"""

from __future__ import annotations

import numpy as np

from jetx.trainer.reward.criteria.base import GrowerState, is_wrong
from jetx.trainer.reward.jit import cached_njit

_is_wrong = cached_njit(inline="always")(is_wrong)
_BIG = np.iinfo(np.int64).max


class ZeroOneLoss:
    """The 0-1 loss of predicted returns over the strict preferences (a `PruneLoss`).

    Args:
        pa, pb, sgn: the strict preferences (compact trajectory indices; sgn +1 when pa is preferred).
        tol: the equality tolerance of the 0-1 rule (`base.equal_tolerance`).
    """

    name = "0-1"

    def __init__(self, pa: np.ndarray, pb: np.ndarray, sgn: np.ndarray, tol: float) -> None:
        self.pa = np.ascontiguousarray(pa, dtype=np.int64)
        self.pb = np.ascontiguousarray(pb, dtype=np.int64)
        self.sgn = np.ascontiguousarray(sgn, dtype=np.float64)
        self.tol = float(tol)
        self.n_strict = int(self.pa.shape[0])

    def count(self, G: np.ndarray) -> int:
        """Number of strict preferences the returns G get wrong."""
        return int(count_wrong(np.ascontiguousarray(G, dtype=np.float64), self.pa, self.pb, self.sgn, self.tol))

    def fraction(self, wrong: int) -> float:
        """A wrong count as a fraction of the strict preferences (0.0 when there are none)."""
        return wrong / self.n_strict if self.n_strict else 0.0

    def loss(self, G: np.ndarray) -> float:
        """The fraction of strict preferences the returns G get wrong."""
        return self.fraction(self.count(G))

    def merge_losses(self, cands: np.ndarray, left: np.ndarray, right: np.ndarray, value: np.ndarray,
                     counts: np.ndarray, G: np.ndarray) -> np.ndarray:
        """The 0-1 loss after each candidate merge (see `base.PruneLoss`)."""
        wrong = merge_wrong(cands, left, right, value, counts, G, self.pa, self.pb, self.sgn, self.tol)
        return wrong / self.n_strict if self.n_strict else np.zeros(len(cands))


class ZeroOneSplit:
    """The 0-1 split search over a grower's leaves (a `SplitCriterion`), with its per-leaf cache.

    Args:
        loss: the 0-1 loss whose preferences and tolerance the search uses.
        n_traj: N, trajectories of the grower.
        capacity: node slots of the grower.
        window, leaf_window: sizes of the top and the smallest interval-pruning windows of the sweep
            (any values >= 1 give the same result; they only change the speed).
    """

    name = "0-1"

    def __init__(self, loss: ZeroOneLoss, n_traj: int, capacity: int, window: int = 128,
                 leaf_window: int = 2) -> None:
        self.loss = loss
        self.tol = loss.tol
        # clearance for the sweep's interval pruning: >> rounding (1e-16 relative), << tol
        self.margin = loss.tol * 1e-3
        self.window = int(window)
        self.leaf_window = int(leaf_window)
        # thresholds, thresholds evaluated, undecided preference evaluations, classifications
        self.sweep_stats = np.zeros(4)
        # per-trajectory CSR of strict preferences, for the sweeps and for cache invalidation
        k = loss.n_strict
        ends = np.concatenate([loss.pa, loss.pb])
        prefs = np.concatenate([np.arange(k), np.arange(k)])
        srt = np.argsort(ends, kind="stable")
        self.tp_idx = np.ascontiguousarray(prefs[srt], dtype=np.int64)
        self.tp_ptr = np.zeros(int(n_traj) + 1, dtype=np.int64)
        np.cumsum(np.bincount(ends, minlength=int(n_traj)), out=self.tp_ptr[1:])
        self.cache_valid = np.zeros(capacity, dtype=np.bool_)
        self.cache_exact = np.zeros(capacity, dtype=np.bool_)
        self.cache_best = np.full(capacity, _BIG, dtype=np.int64)
        self.cache_feat = np.full(capacity, -1, dtype=np.int64)
        self.cache_pos = np.full(capacity, -1, dtype=np.int64)

    def best_split(self, grower: GrowerState, use_bound: bool = True) -> tuple[int, int, int, int] | None:
        """The 0-1 best split of the grower's tree: (wrong count after it, node, feature, position).

        With `use_bound`, None unless some split strictly lowers the wrong count (and then the best
        one); without it, the best candidate overall (None only when no leaf has a threshold). Ties:
        lowest node id, then feature, then threshold. None at once without strict preferences.
        """
        if self.loss.n_strict == 0:
            return None
        leaves = np.asarray(grower.leaves, dtype=np.int64)
        const = np.zeros(len(leaves), dtype=np.int64)
        wrong, node = best_splits_01(
            grower.Xt, grower.order, grower.step_traj, grower.y, grower.G, leaves, grower.seg_start,
            grower.seg_end, grower.node_sum, self.loss.pa, self.loss.pb, self.loss.sgn, self.tp_ptr,
            self.tp_idx, grower.n_traj, self.tol, self.loss.count(grower.G), use_bound, self.cache_valid,
            self.cache_exact, self.cache_best, self.cache_feat, self.cache_pos, const, self.margin,
            self.window, self.leaf_window, self.sweep_stats,
        )
        if node < 0:
            return None
        return int(wrong), int(node), int(self.cache_feat[node]), int(self.cache_pos[node])

    def node_split(self, grower: GrowerState, node: int) -> None:
        """Drop the cached best splits that the split of `node` may have changed.

        A leaf's sweep depends on the returns of the ends of the preferences touching it; splitting
        `node` changes only the returns of trajectories visiting it (A). So a leaf stays valid iff no
        trajectory in it is in A or shares a strict preference with one in A. The children start
        their scan with the parent's split feature (they often split on it too).
        """
        counts, pa, pb = grower.counts, self.loss.pa, self.loss.pb
        in_a = counts[:, node] > 0
        touched = in_a.copy()
        hit = in_a[pa] | in_a[pb]
        touched[pa[hit]] = True
        touched[pb[hit]] = True
        leaves = np.asarray(grower.leaves)
        valid = self.cache_valid[leaves]
        if valid.any():
            cand = leaves[valid]
            stale = (counts[touched][:, cand] > 0).any(axis=0)
            self.cache_valid[cand[stale]] = False
        self.cache_valid[node] = False
        for child in (grower.left[node], grower.right[node]):
            self.cache_valid[child] = False
            self.cache_feat[child] = grower.feature[node]


# -------------------------------------------------------------------------------------------------
# kernels
# -------------------------------------------------------------------------------------------------


@cached_njit()
def count_wrong(G: np.ndarray, pa: np.ndarray, pb: np.ndarray, sgn: np.ndarray, tol: float) -> int:
    """Number of strict preferences whose direction the returns G get wrong (ties count as wrong)."""
    w = 0
    for k in range(pa.shape[0]):
        if _is_wrong(sgn[k] * (G[pa[k]] - G[pb[k]]), tol):
            w += 1
    return w



@cached_njit()
def _leaf_setup(
    order: np.ndarray,
    start: int,
    end: int,
    leaf_reward: float,
    step_traj: np.ndarray,
    G: np.ndarray,
    pa: np.ndarray,
    pb: np.ndarray,
    sgn: np.ndarray,
    tp_ptr: np.ndarray,
    tp_idx: np.ndarray,
    tol: float,
    cnt: np.ndarray,
    mark: np.ndarray,
):
    """Preferences touching one leaf, with the constant parts of their margins.

    For a trajectory i with c_i timesteps in the leaf, cL_i of them left of a candidate threshold, the
    enlarged tree predicts G_i' = base_i + c_i * r_R + cL_i * (r_L - r_R), base_i = G_i - c_i * r_leaf.
    A touching preference k is right iff B[k] + C[k] * r_R + E[k] * (r_L - r_R) > tol, with
    B = sgn (base_a - base_b), C = sgn (c_a - c_b), E = sgn (cL_a - cL_b) (what the sweep varies).
    `cnt` and `mark` are caller scratch ([N] zeros and [K] False), restored before return.

    Returns:
        (B, C, S = sgn, LA, LB = the preferences' trajectories, wrong_now = touching preferences wrong
         at the current G), over the touching preferences in order of first touch.
    """
    # timesteps per trajectory in the leaf
    n_tr = 0
    trajs = np.empty(end - start, dtype=np.int64)
    for j in range(start, end):
        i = step_traj[order[0, j]]
        if cnt[i] == 0:
            trajs[n_tr] = i
            n_tr += 1
        cnt[i] += 1
    # touching preferences, deduplicated (both ends may be in the leaf)
    n_touch = 0
    for q in range(n_tr):
        i = trajs[q]
        n_touch += tp_ptr[i + 1] - tp_ptr[i]
    touch = np.empty(n_touch, dtype=np.int64)
    t = 0
    for q in range(n_tr):
        i = trajs[q]
        for e in range(tp_ptr[i], tp_ptr[i + 1]):
            k = tp_idx[e]
            if not mark[k]:
                mark[k] = True
                touch[t] = k
                t += 1
    B = np.empty(t)
    C = np.empty(t)
    S = np.empty(t)
    LA = np.empty(t, dtype=np.int64)
    LB = np.empty(t, dtype=np.int64)
    wrong_now = 0
    for j in range(t):
        k = touch[j]
        a = pa[k]
        b = pb[k]
        LA[j] = a
        LB[j] = b
        S[j] = sgn[k]
        ca = cnt[a]
        cb = cnt[b]
        B[j] = sgn[k] * ((G[a] - ca * leaf_reward) - (G[b] - cb * leaf_reward))
        C[j] = sgn[k] * (ca - cb)
        if _is_wrong(sgn[k] * (G[a] - G[b]), tol):
            wrong_now += 1
    # restore scratch
    for j in range(t):
        mark[touch[j]] = False
    for q in range(n_tr):
        cnt[trajs[q]] = 0
    return B, C, S, LA, LB, wrong_now


@cached_njit()
def _sweep_01(
    Xt: np.ndarray,
    order: np.ndarray,
    f: int,
    start: int,
    end: int,
    total: float,
    y: np.ndarray,
    step_traj: np.ndarray,
    B: np.ndarray,
    C: np.ndarray,
    S: np.ndarray,
    LA: np.ndarray,
    LB: np.ndarray,
    n_traj: int,
    tol: float,
    margin: float,
    window: int,
    leaf_window: int,
    limit: int,
    shared: np.ndarray,
    stats: np.ndarray,
    scratch_f: np.ndarray,
    scratch_ok: np.ndarray,
    cl: np.ndarray,
    in_win: np.ndarray,
    und: np.ndarray,
) -> tuple[int, int]:
    """Best threshold of feature f in one leaf: (fewest wrong touching preferences, its position).

    Position j means the threshold between order[f, j] and order[f, j + 1]; the lowest threshold wins
    ties. Only candidates with fewer than `limit` wrong, or fewer than or as few as `shared[0]` (the
    best of the leaf's other features so far, updated here), can matter to the caller; others may be
    pruned, so a result >= limit only says the feature has nothing below `limit`. Returns
    (int64 max, -1) when nothing was found.

    Exact pruning of the sweep (a branch-and-bound over thresholds): the positions are cut into windows
    of `window`, each bisected down to `leaf_window` positions. Over a window, a preference's margin
    B + C r_R + E (r_L - r_R) is bounded by interval arithmetic from the window's ranges of r_R and
    r_L - r_R and of E = S (cL[LA] - cL[LB]), which rises by at most the timesteps of the preferred
    end moving left in the window and falls by at most those of the other end. Preferences provably right throughout are dropped,
    provably wrong ones counted once; a sub-window re-classifies only its parent's undecided ones. A
    window whose provably-wrong count reaches the bound is skipped (classification stops as soon as it
    does; the preferences come most-wrong first, so that is early), otherwise small windows evaluate
    the undecided preferences at each threshold. A decision needs a clearance of `margin` (far above
    rounding error, far below `tol`), so it always agrees with the per-threshold evaluation and the
    result is exactly that of the plain sweep. `stats` ([4] float) accumulates: thresholds,
    thresholds evaluated, undecided preference evaluations, preference classifications.

    Scratch (allocated once per search by the caller): scratch_f [2, >= n], scratch_ok [>= n], and
    cl, in_win [N] zeros (left zero on return), und [levels, >= t].
    """
    t = B.shape[0]
    n = end - start
    m = n - 1  # sweep positions j = start .. end - 2, stored at index j - start
    tol_right = tol + margin  # a margin above this is right at every threshold of a window
    tol_wrong = tol - margin  # one at most this is wrong at every threshold
    big = np.iinfo(np.int64).max
    max_levels = und.shape[0]
    # child rewards at every position (the same running sum a plain sweep would use)
    rr = scratch_f[0]
    dd = scratch_f[1]
    ok = scratch_ok
    run = 0.0
    for j in range(m):
        s = order[f, start + j]
        run += y[s]
        ok[j] = False
        if Xt[f, s] < Xt[f, order[f, start + j + 1]]:
            ok[j] = True
            n_left = j + 1
            r_right = (total - run) / (n - n_left)
            rr[j] = r_right
            dd[j] = run / n_left - r_right
            stats[0] += 1
    # E of preference q is S[q] * (cl[LA[q]] - cl[LB[q]]): per-trajectory left counts make moving a
    # timestep one write instead of one per preference of its trajectory; in_win counts the
    # timesteps of each trajectory in the current window
    n_und = np.zeros(max_levels, dtype=np.int64)
    always = np.zeros(max_levels, dtype=np.int64)
    st_lo = np.empty(max_levels, dtype=np.int64)
    st_hi = np.empty(max_levels, dtype=np.int64)
    st_lvl = np.empty(max_levels, dtype=np.int64)
    best = big
    best_pos = -1
    for w0 in range(0, m, window):
        st_lo[0] = w0
        st_hi[0] = min(w0 + window, m)
        st_lvl[0] = 0
        sp = 1
        while sp > 0:
            sp -= 1
            j1 = st_lo[sp]
            j2 = st_hi[sp]
            lvl = st_lvl[sp]
            # windows with an always-wrong count >= lim cannot hold a useful candidate
            other = shared[0]
            lim = min(best, limit, other + 1 if other < big else big)
            r_lo = np.inf
            r_hi = -np.inf
            d_lo = np.inf
            d_hi = -np.inf
            for j in range(j1, j2):
                if ok[j]:
                    r_lo = min(r_lo, rr[j])
                    r_hi = max(r_hi, rr[j])
                    d_lo = min(d_lo, dd[j])
                    d_hi = max(d_hi, dd[j])
            skip = r_lo > r_hi  # no valid threshold in the window
            if not skip:
                for j in range(j1, j2):
                    in_win[step_traj[order[f, start + j]]] += 1.0
                cnt = 0
                aw = 0 if lvl == 0 else always[lvl - 1]
                n_parent = t if lvl == 0 else n_und[lvl - 1]
                done = 0
                for u in range(n_parent):
                    if aw >= lim:
                        skip = True
                        break
                    done += 1
                    q = u if lvl == 0 else und[lvl - 1, u]
                    c = C[q]
                    ta = LA[q]
                    tb = LB[q]
                    # cL_a and cL_b only grow in the window, so E moves up by at most the preferred
                    # end's steps in it and down by at most the other end's: e_lo = ev - iw_b,
                    # e_hi = ev + iw_a for S = +1 (swapped for S = -1); exact in float (integers)
                    ev = S[q] * (cl[ta] - cl[tb])
                    mv = in_win[ta] + in_win[tb]
                    dm = S[q] * (in_win[ta] - in_win[tb])
                    e_lo = ev - 0.5 * (mv - dm)
                    e_hi = ev + 0.5 * (mv + dm)
                    p1 = e_lo * d_lo
                    p2 = e_lo * d_hi
                    p3 = e_hi * d_lo
                    p4 = e_hi * d_hi
                    lo = B[q] + min(c * r_lo, c * r_hi) + min(min(p1, p2), min(p3, p4))
                    if not _is_wrong(lo, tol_right):  # right throughout, with clearance
                        continue
                    hi = B[q] + max(c * r_lo, c * r_hi) + max(max(p1, p2), max(p3, p4))
                    if _is_wrong(hi, tol_wrong):  # wrong throughout, with clearance
                        aw += 1
                        continue
                    und[lvl, cnt] = q
                    cnt += 1
                stats[3] += done
                for j in range(j1, j2):
                    in_win[step_traj[order[f, start + j]]] = 0.0
                n_und[lvl] = cnt
                always[lvl] = aw
                skip = skip or aw >= lim
            if not skip and j2 - j1 > leaf_window and lvl + 1 < max_levels and sp + 2 <= max_levels:
                mid = (j1 + j2) // 2
                st_lo[sp] = mid  # right half, popped after the left one
                st_hi[sp] = j2
                st_lvl[sp] = lvl + 1
                st_lo[sp + 1] = j1
                st_hi[sp + 1] = mid
                st_lvl[sp + 1] = lvl + 1
                sp += 2
                continue
            # move the window's timesteps left, evaluating the undecided preferences at each threshold
            for j in range(j1, j2):
                cl[step_traj[order[f, start + j]]] += 1.0
                if skip or not ok[j]:
                    continue
                r_right = rr[j]
                delta = dd[j]
                w = always[lvl]
                k_und = n_und[lvl]
                for u in range(k_und):
                    q = und[lvl, u]
                    ev = S[q] * (cl[LA[q]] - cl[LB[q]])
                    w += _is_wrong(B[q] + C[q] * r_right + ev * delta, tol)
                stats[1] += 1
                stats[2] += k_und
                if w < best:
                    best = w
                    best_pos = start + j
                    if w < shared[0]:
                        shared[0] = w
    for j in range(m + 1):
        cl[step_traj[order[f, start + j]]] = 0.0
    return best, best_pos


@cached_njit()
def _eval_candidate(
    order: np.ndarray,
    f: int,
    start: int,
    end: int,
    pos: int,
    total: float,
    y: np.ndarray,
    step_traj: np.ndarray,
    B: np.ndarray,
    C: np.ndarray,
    S: np.ndarray,
    LA: np.ndarray,
    LB: np.ndarray,
    cl: np.ndarray,
    tol: float,
) -> int:
    """Wrong touching preferences of the split at sweep position `pos` of feature f.

    Computed with exactly the arithmetic of `_sweep_01` (same running sum, same margin expression), so
    it equals what the sweep finds there. `cl` is [N] zero scratch, restored before return.
    """
    run = 0.0
    for j in range(start, pos + 1):
        s = order[f, j]
        run += y[s]
        cl[step_traj[s]] += 1.0
    n_left = pos - start + 1
    r_right = (total - run) / (end - start - n_left)
    delta = run / n_left - r_right
    w = 0
    for q in range(B.shape[0]):
        ev = S[q] * (cl[LA[q]] - cl[LB[q]])
        w += _is_wrong(B[q] + C[q] * r_right + ev * delta, tol)
    for j in range(start, pos + 1):
        cl[step_traj[order[f, j]]] = 0.0
    return w


@cached_njit()
def best_splits_01(
    Xt: np.ndarray,
    order: np.ndarray,
    step_traj: np.ndarray,
    y: np.ndarray,
    G: np.ndarray,
    leaves: np.ndarray,
    seg_start: np.ndarray,
    seg_end: np.ndarray,
    node_sum: np.ndarray,
    pa: np.ndarray,
    pb: np.ndarray,
    sgn: np.ndarray,
    tp_ptr: np.ndarray,
    tp_idx: np.ndarray,
    n_traj: int,
    tol: float,
    cur_wrong: int,
    use_bound: bool,
    cache_valid: np.ndarray,
    cache_exact: np.ndarray,
    cache_best: np.ndarray,
    cache_feat: np.ndarray,
    cache_pos: np.ndarray,
    const_out: np.ndarray,
    margin: float,
    window: int,
    leaf_window: int,
    stats: np.ndarray,
) -> tuple[int, int]:
    """The 0-1 best split over all leaves: (loss, node) of the winner, (int64 max, -1) if none.

    The loss of splitting leaf l is const[l] + (wrong touching preferences after the split), where
    const[l] = wrong preferences with no end in l (unaffected by splitting l); const_out[q] gets it for
    leaves[q]. Candidates are ordered by (loss, node id, feature, threshold); with `use_bound` only
    losses below cur_wrong count. Per leaf `node` the cache holds, while cache_valid[node], either the
    exact best (touching count cache_best, feature, position; cache_exact) or only a lower bound on
    the touching count (cache_best, not exact) when the leaf was pruned because it could not win.

    Leaves are visited in increasing const order; each is skipped when const + its known lower bound
    cannot beat the best candidate so far, else scanned feature by feature with that bound (and the
    best of the leaf's earlier features) passed down to prune the sweeps. cache_feat[node] of a leaf
    that is not exactly cached is a hint: that feature is scanned first. All pruning is exact: the
    winner is the same as a full scan's.
    """
    n_leaves = leaves.shape[0]
    n_feat = Xt.shape[0]
    big = np.iinfo(np.int64).max
    cnt = np.zeros(n_traj, dtype=np.int64)
    mark = np.zeros(pa.shape[0], dtype=np.bool_)
    # the incumbent: (best_loss, best_node); with use_bound the sentinel (cur_wrong, -1) loses ties
    if use_bound:
        best_loss = cur_wrong
        best_node = -1
    else:
        best_loss = big
        best_node = big
    # pass 1 (cheap: touching preferences only): const of every leaf; exact cached results and, for a
    # leaf whose cache was invalidated, its previous best split re-evaluated now (a real candidate, so
    # a valid incumbent) make the bound tight before any sweep runs
    cl = np.zeros(n_traj)
    for q in range(n_leaves):
        node = leaves[q]
        st = seg_start[node]
        en = seg_end[node]
        exact = cache_valid[node] and cache_exact[node]
        warm = not exact and cache_pos[node] >= 0 and en - st >= 2
        B, C, S, LA, LB, wrong_now = _leaf_setup(
            order, st, en, node_sum[node] / max(en - st, 1), step_traj, G, pa, pb, sgn, tp_ptr, tp_idx,
            tol, cnt, mark,
        )
        c = cur_wrong - wrong_now
        const_out[q] = c
        loss = big
        if exact and cache_best[node] < big:
            loss = c + cache_best[node]
        elif warm:
            loss = c + _eval_candidate(
                order, cache_feat[node], st, en, cache_pos[node], node_sum[node], y, step_traj, B, C, S,
                LA, LB, cl, tol,
            )
        if loss < big and (loss < best_loss or (loss == best_loss and node < best_node)):
            best_loss = loss
            best_node = node
    # scratch of the sweeps, allocated once: bisection depth log2(window / leaf_window) + 1 levels
    levels = 2
    w_size = window
    while w_size > max(leaf_window, 1):
        w_size = (w_size + 1) // 2
        levels += 1
    n_steps = step_traj.shape[0]
    scratch_f = np.empty((2, n_steps))
    scratch_ok = np.zeros(n_steps, dtype=np.bool_)
    in_win = np.zeros(n_traj)
    und = np.empty((levels, pa.shape[0]), dtype=np.int64)
    scan_order = np.argsort(const_out, kind="mergesort")
    feat_best = np.empty(n_feat, dtype=np.int64)
    feat_pos = np.empty(n_feat, dtype=np.int64)
    shared = np.empty(1, dtype=np.int64)
    for r in range(n_leaves):
        q = scan_order[r]
        node = leaves[q]
        if cache_valid[node] and cache_exact[node]:
            continue
        c = const_out[q]
        # touching counts below `limit` can beat the incumbent (ties win only for a smaller node id, or
        # for the incumbent's own node, whose canonical tie-break the scan must find)
        if best_loss == big:
            limit = big
        else:
            limit = best_loss - c + (1 if node <= best_node else 0)
        if cache_valid[node] and cache_best[node] >= limit:
            continue  # its known lower bound already rules it out
        if limit <= 0:
            cache_valid[node] = True
            cache_exact[node] = False
            cache_best[node] = 0
            continue
        st = seg_start[node]
        en = seg_end[node]
        n = en - st
        if n < 2:
            cache_valid[node] = True
            cache_exact[node] = True
            cache_best[node] = big
            continue
        B, C, S, LA, LB, wrong_now = _leaf_setup(
            order, st, en, node_sum[node] / n, step_traj, G, pa, pb, sgn, tp_ptr, tp_idx, tol, cnt, mark
        )
        # most clearly wrong first, so that provably-wrong counts reach the bound early
        cur = np.empty(B.shape[0])
        for j in range(B.shape[0]):
            cur[j] = S[j] * (G[LA[j]] - G[LB[j]])
        srt = np.argsort(cur, kind="mergesort")
        B = B[srt]
        C = C[srt]
        S = S[srt]
        LA = LA[srt]
        LB = LB[srt]
        total = node_sum[node]
        shared[0] = big
        # the feature that won here last time (or the parent's split feature) first: its result makes
        # the bound for the other features tight; the order cannot change the result
        hint = cache_feat[node] if cache_feat[node] >= 0 else 0
        for idx in range(n_feat):
            f = hint if idx == 0 else (idx - 1 if idx - 1 < hint else idx)
            w, pos = _sweep_01(
                Xt, order, f, st, en, total, y, step_traj, B, C, S, LA, LB, n_traj, tol, margin, window,
                leaf_window, limit, shared, stats, scratch_f, scratch_ok, cl, in_win, und,
            )
            feat_best[f] = w
            feat_pos[f] = pos
        bw = big
        bf = -1
        bp = -1
        for f in range(n_feat):
            if feat_pos[f] >= 0 and feat_best[f] < bw:
                bw = feat_best[f]
                bf = f
                bp = feat_pos[f]
        cache_valid[node] = True
        if bw < limit:
            cache_exact[node] = True
            cache_best[node] = bw
            cache_feat[node] = bf
            cache_pos[node] = bp
            loss = c + bw
            if loss < best_loss or (loss == best_loss and node <= best_node):
                best_loss = loss
                best_node = node
        else:
            cache_exact[node] = False
            cache_best[node] = limit  # nothing below the limit: a lower bound
    if best_node < 0 or best_node == big or best_loss == big:
        return big, -1
    return best_loss, best_node



@cached_njit()
def merge_wrong(
    cands: np.ndarray,
    left: np.ndarray,
    right: np.ndarray,
    value: np.ndarray,
    counts: np.ndarray,
    G: np.ndarray,
    pa: np.ndarray,
    pb: np.ndarray,
    sgn: np.ndarray,
    tol: float,
) -> np.ndarray:
    """Wrong strict preferences after merging each candidate node's two leaf children into one leaf.

    counts[i, node] is trajectory i's timesteps in node; merging u, v into p changes G_i by
    counts[i, u] (r_p - r_u) + counts[i, v] (r_p - r_v).
    """
    out = np.zeros(cands.shape[0], dtype=np.int64)
    for c in range(cands.shape[0]):
        p = cands[c]
        u = left[p]
        v = right[p]
        du = value[p] - value[u]
        dv = value[p] - value[v]
        w = 0
        for k in range(pa.shape[0]):
            a = pa[k]
            b = pb[k]
            ga = G[a] + counts[a, u] * du + counts[a, v] * dv
            gb = G[b] + counts[b, u] * du + counts[b, v] * dv
            if _is_wrong(sgn[k] * (ga - gb), tol):
                w += 1
        out[c] = w
    return out

