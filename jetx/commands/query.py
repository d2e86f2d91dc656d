"""The `jetx query` command: the next pairs to ask about logged flights.

For people with logged flights and no simulator: read a trajectories file and the preferences answered so
far (`jetx fit`'s formats, `jetx.trainer.reward.tabular`; the preferences file may be absent or empty for
the first round), ask a pair-selection strategy (`jetx.trainer.loop.query`) for the next `n` pairs among
every pair nobody has answered, and print them as CSV, ``a,b,why``: the two trajectory ids and one line
of why the strategy picked the pair. With `out` the same rows go to a CSV (or Parquet) file; add a `p`
column (P(a preferred to b), and `annotator` if the preferences file has one) and append the rows to the
preferences file for the next `jetx fit` or `jetx query`.
"""

from __future__ import annotations

import csv
import io
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from jetx.errors import JetxError
from jetx.limits import check_seed
from jetx.trainer.loop.query import Query, QueryData, candidate_pairs, get_strategy, select_pairs
from jetx.trainer.reward import tabular
from jetx.trainer.reward.recipes import recipe_for


@dataclass
class QueryResult:
    """The pairs `jetx query` suggests, and what they were chosen from."""

    pairs: list[Query]
    strategy: str
    n_trajectories: int
    n_answered: int
    n_candidates: int
    seconds: float
    note: str | None = None  # feature columns left out for having no values


def query_files(trajectories: str | Path, preferences: str | Path | None = None, n: int = 10,
                strategy: str = "random", seed: int = 0, features: str | None = None, split: str = "0-1",
                return_sign: str = "positive", annotator: str | None = None, recipe: str = "jetx") -> QueryResult:
    """The next `n` pairs of `trajectories` to ask, given the answered `preferences` (None: none yet).

    Args:
        trajectories, preferences: files in `jetx fit`'s formats; every (a, b) of the preferences must be
            a trajectory of the trajectories file.
        n: how many pairs (>= 1).
        strategy: a name from `jetx.trainer.loop.query.STRATEGIES`.
        seed: seed of the strategy's random generator (same seed and files, same pairs).
        features: comma-separated feature columns (default: every numeric column but traj and t).
        split, return_sign: settings of any reward tree the strategy fits (as `jetx fit --split/--sign`).
        annotator: learn only from this annotator's answers (pairs anyone answered are still excluded).
        recipe: recipe of those trees, 'jetx' (default) or 'paper' (as `jetx fit --recipe`; `split` is the
            paper's).

    Raises:
        JetxError: n not positive, an unknown strategy or recipe, a split with the jetx recipe, bad files
            (one line naming the problem).
    """
    if isinstance(n, bool) or int(n) != n or n < 1:
        raise JetxError(f"--n must be a positive integer, got {n}")
    check_seed(seed)
    get_strategy(strategy)
    if return_sign not in ("positive", "negative"):
        raise JetxError(f"--sign must be positive or negative, got {return_sign!r}")
    if recipe not in ("paper", "jetx"):
        raise JetxError(f"--recipe must be paper or jetx, got {recipe!r}")
    if recipe == "jetx" and split != "0-1":
        raise JetxError(f"--split {split} belongs to the paper recipe; jetx's recipe grows on the preferences")
    t0 = time.perf_counter()
    feats = None if features is None else [f.strip() for f in features.split(",") if f.strip()]
    trajs = tabular.load_trajectories(trajectories, feats)
    ids = np.unique(trajs.traj)
    if preferences is None:
        prefs = tabular.PreferenceTable(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0), [], "")
    else:
        prefs = tabular.load_preferences(preferences, known=ids, known_source=str(trajectories), allow_empty=True)
    answered = {(min(x, y), max(x, y)) for x, y in zip(prefs.a.tolist(), prefs.b.tolist())}
    keep = np.ones(len(prefs), dtype=bool)
    if annotator is not None:
        keep = np.array([who == annotator for who in prefs.annotator], dtype=bool)
    data = QueryData(trajs.X, trajs.traj, prefs.a[keep], prefs.b[keep], prefs.p[keep], trajs.feature_names,
                     recipe_for(recipe, split=split if recipe == "paper" else None, return_sign=return_sign))
    candidates = candidate_pairs(ids, answered)
    pairs = select_pairs(strategy, data, int(n), np.random.default_rng(seed), candidates=candidates)
    return QueryResult(pairs, strategy, len(ids), len(answered), len(candidates), time.perf_counter() - t0,
                       trajs.empty_note())


def pairs_csv(pairs: list[Query]) -> str:
    """The pairs as CSV text with header ``a,b,why``."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["a", "b", "why"])
    writer.writerows([q.a, q.b, q.reason] for q in pairs)
    return buf.getvalue()


def query_command(trajectories: str | Path, preferences: str | Path | None = None, n: int = 10,
                  strategy: str = "random", out: str | Path | None = None, seed: int = 0,
                  features: str | None = None, split: str = "0-1", return_sign: str = "positive",
                  annotator: str | None = None, recipe: str = "jetx") -> None:
    """`jetx query`: print the next pairs as CSV (and write them to `out`: .csv, .parquet or .pq); a summary
    line on stderr."""
    if out is not None:
        tabular.check_table_output(out)  # before the work: a bad --out fails at once
    res = query_files(trajectories, preferences, n, strategy, seed, features, split, return_sign, annotator,
                      recipe)
    text = pairs_csv(res.pairs)
    if res.note:
        print(f"note: {res.note}", file=sys.stderr)
    if out is not None:
        tabular.write_rows({"a": np.array([q.a for q in res.pairs], dtype=np.int64),
                            "b": np.array([q.b for q in res.pairs], dtype=np.int64),
                            "why": np.array([q.reason for q in res.pairs], dtype=object)}, out)
    sys.stdout.write(text)
    short = f" (only {len(res.pairs)} unanswered pairs remain)" if len(res.pairs) < n else ""
    print(f"{len(res.pairs)} pairs by {res.strategy} from {res.n_candidates} unanswered pairs of "
          f"{res.n_trajectories} trajectories ({res.n_answered} answered){short}; {res.seconds:.2f} s"
          + (f"; wrote {out}" if out is not None else ""), file=sys.stderr)

