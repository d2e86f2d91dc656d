"""The run store: one SQLite file per run (`RUN/run.sqlite`), crash-safe and self-describing.

Everything a run produces lives here: its configuration and library versions, every trajectory, every
preference (with who gave it and when), every reward-model update (tree JSON or NN weights, with losses)
and per-episode metrics. The online loop writes one transaction per episode in WAL mode, so a killed
process loses at most the episode in flight; explain and viz open it read-only.

Schema (version 1; `meta` holds `schema = jetx.run` and `schema_version`)::

    meta(key TEXT PRIMARY KEY, value TEXT)            -- schema, schema_version, created, config (JSON),
                                                      -- versions (JSON), status, and loop bookkeeping
    trajectories(id INTEGER PRIMARY KEY,              -- trajectory id (0, 1, ... in episode order)
                 episode INTEGER,                     -- online episode that flew it (NULL: imported)
                 task TEXT, seed INTEGER, policy TEXT,
                 length INTEGER,                      -- T transitions
                 end_reason TEXT, oracle_return REAL,
                 states BLOB, actions BLOB, features BLOB, oracle_rewards BLOB,  -- .npy arrays
                 leaf_ids BLOB,                       -- .npy int array [T] under the model that flew it
                 info TEXT, created REAL)             -- JSON; unix time
    preferences(id INTEGER PRIMARY KEY AUTOINCREMENT, -- order of arrival
                a INTEGER, b INTEGER,                 -- trajectory ids
                p REAL,                               -- P(a preferred to b); 0.5 = about the same
                annotator TEXT, episode INTEGER, created REAL,
                time_spent_s REAL, confidence REAL,   -- human labelling extras (NULL for oracles)
                UNIQUE (a, b, annotator))
    updates(id INTEGER PRIMARY KEY,                   -- update number 1, 2, ...
            episode INTEGER, model_kind TEXT,         -- a model of loop.config.MODELS
            model_json TEXT, model_blob BLOB,         -- tree JSON, or NN weights (torch.save bytes)
            n_leaves INTEGER, loss_01 REAL, loss_nll REAL, fit_s REAL, info TEXT, created REAL)
    metrics(episode INTEGER PRIMARY KEY, data TEXT)   -- JSON object of that episode's metrics
    artifacts(name TEXT PRIMARY KEY,                  -- named blobs a run needs beyond the rows above:
              data BLOB, info TEXT, created REAL)     -- 'reference' (evaluation data set and ORR medians,
                                                      -- .npz), 'nn_state' (the NN's weights and Adam
                                                      -- moments at the latest update, for resuming),
                                                      -- 'eval/<n>' (a `jetx eval` result, JSON); info JSON

The online loop also keeps in `meta` (JSON): `episodes_done` (int, written in each episode's
transaction) and `sessions` (one object per training process: pid, start time, episodes from/to,
status, and its wall-time split `fly_s`, `fit_s`, ..., `run_s`).
"""

from __future__ import annotations

import io
import json
import sqlite3
import time
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from jetx.errors import JetxError
from jetx.fs import sqlite_readonly_uri
from jetx.trainer.reward.tree import RewardTree
from jetx.trainer.flight.trajectory import Trajectory

SCHEMA = "jetx.run"
SCHEMA_VERSION = 1
STORE_FILENAME = "run.sqlite"

_DDL = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS trajectories (
    id INTEGER PRIMARY KEY, episode INTEGER, task TEXT NOT NULL, seed INTEGER, policy TEXT,
    length INTEGER NOT NULL, end_reason TEXT, oracle_return REAL,
    states BLOB NOT NULL, actions BLOB NOT NULL, features BLOB NOT NULL, oracle_rewards BLOB,
    leaf_ids BLOB, info TEXT, created REAL NOT NULL);
CREATE TABLE IF NOT EXISTS preferences (
    id INTEGER PRIMARY KEY AUTOINCREMENT, a INTEGER NOT NULL REFERENCES trajectories(id),
    b INTEGER NOT NULL REFERENCES trajectories(id), p REAL NOT NULL CHECK (p >= 0 AND p <= 1),
    annotator TEXT NOT NULL, episode INTEGER, created REAL NOT NULL, time_spent_s REAL,
    confidence REAL, CHECK (a != b), UNIQUE (a, b, annotator));
CREATE TABLE IF NOT EXISTS updates (
    id INTEGER PRIMARY KEY, episode INTEGER, model_kind TEXT NOT NULL, model_json TEXT,
    model_blob BLOB, n_leaves INTEGER, loss_01 REAL, loss_nll REAL, fit_s REAL, info TEXT,
    created REAL NOT NULL);
CREATE TABLE IF NOT EXISTS metrics (episode INTEGER PRIMARY KEY, data TEXT NOT NULL);
"""
# Added after schema 1 first shipped; additive, so stores without it are still version 1 and get it on
# their first artifact write.
_ARTIFACTS_DDL = (
    "CREATE TABLE IF NOT EXISTS artifacts ("
    "name TEXT PRIMARY KEY, data BLOB NOT NULL, info TEXT, created REAL NOT NULL)"
)


@dataclass
class Preferences:
    """All preferences of a run, as aligned arrays in order of arrival."""

    id: np.ndarray
    a: np.ndarray
    b: np.ndarray
    p: np.ndarray
    annotator: list[str]
    episode: np.ndarray
    created: np.ndarray

    def __len__(self) -> int:
        return int(self.a.shape[0])

    def select(self, mask: np.ndarray) -> "Preferences":
        """The preferences where boolean `mask` is true."""
        return Preferences(
            self.id[mask], self.a[mask], self.b[mask], self.p[mask],
            [n for n, keep in zip(self.annotator, mask) if keep], self.episode[mask], self.created[mask],
        )


@dataclass
class Update:
    """One reward-model update as stored."""

    number: int
    episode: int | None
    model_kind: str
    model_json: str | None
    model_blob: bytes | None
    n_leaves: int | None
    loss_01: float | None
    loss_nll: float | None
    fit_s: float | None
    info: dict[str, Any]


def _to_blob(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(array), allow_pickle=False)
    return buf.getvalue()


def _from_blob(blob: bytes | None, what: str = "array") -> np.ndarray | None:
    """Decode a stored .npy array; JetxError naming `what` when the bytes are not one (no pickles)."""
    if blob is None:
        return None
    try:
        return np.load(io.BytesIO(blob), allow_pickle=False)
    except (ValueError, OSError, EOFError, TypeError) as exc:
        raise JetxError(f"{what} is damaged (not a numpy array: {_first_line(exc)})") from None


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return (text[0] if text else exc.__class__.__name__)[:120]


def _blob_header_problem(head: bytes, length: int) -> str | None:
    """Why the start `head` of a stored .npy blob of `length` bytes cannot be an array, or None.

    Reads only the header (magic, version, dtype, shape), so a whole run can be checked on open cheaply.
    """
    buf = io.BytesIO(head)
    try:
        major, _ = np.lib.format.read_magic(buf)
        if major == 1:
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(buf)
        elif major in (2, 3):
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(buf)
        else:
            return f"unknown .npy version {major}"
    except (ValueError, OSError, EOFError, SyntaxError, TypeError) as exc:
        return _first_line(exc)
    if dtype.hasobject:
        return "holds Python objects"
    need = buf.tell() + int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    if need != length:
        return f"{length} bytes where its header needs {need}"
    return None


def _loads(text: str | None, what: str, default: Any = None) -> Any:
    """JSON text from the store; JetxError naming `what` when it is not JSON."""
    if text is None:
        return default
    try:
        return json.loads(text)
    except (json.JSONDecodeError, TypeError, RecursionError) as exc:
        raise JetxError(f"{what} is damaged (not JSON: {_first_line(exc)})") from None


def store_path(run: str | Path) -> Path:
    """The SQLite file of a run given as its folder (or as the file itself)."""
    run = Path(run)
    return run if run.suffix == ".sqlite" else run / STORE_FILENAME


class RunStore:
    """A run's SQLite store. Use `RunStore.create` for a new run and `RunStore.open` for an existing one."""

    def __init__(self, conn: sqlite3.Connection, path: Path, readonly: bool) -> None:
        self._conn = conn
        self.path = path
        self.readonly = readonly
        self._in_transaction = False

    # -- opening -------------------------------------------------------------------------------------

    @classmethod
    def create(cls, run_dir: str | Path, config: dict[str, Any]) -> "RunStore":
        """Create a new run folder and store; JetxError if a run already exists there."""
        path = store_path(run_dir)
        if path.exists():
            raise JetxError(f"{path.parent}: a run already exists there (use --resume, or another --run)")
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise JetxError(f"{path.parent}: cannot create run folder ({exc.strerror})")
        # Build the store under a temporary name and link it into place only when complete, so a process
        # killed during creation never leaves a table-less run.sqlite that blocks both --run and --resume.
        # (Rollback journal while building: a WAL file would not follow the rename.)
        import os

        from jetx.versions import versions

        tmp = path.with_name(f".{path.name}.creating-{os.getpid()}")
        tmp.unlink(missing_ok=True)
        conn = sqlite3.connect(tmp, isolation_level=None, timeout=30.0)
        try:
            conn.execute("BEGIN IMMEDIATE")
            for stmt in _DDL.strip().split(";\n"):
                if stmt.strip():
                    conn.execute(stmt)
            conn.execute(_ARTIFACTS_DDL)
            rows = [("schema", SCHEMA), ("schema_version", str(SCHEMA_VERSION)), ("created", repr(time.time())),
                    ("config", json.dumps(config, sort_keys=True)),
                    ("versions", json.dumps(versions(), sort_keys=True)), ("status", "created")]
            conn.executemany("INSERT OR REPLACE INTO meta(key, value) VALUES (?, ?)", rows)
            conn.execute("COMMIT")
        finally:
            conn.close()
        try:
            os.link(tmp, path)  # atomic and never overwrites a run created meanwhile
        except FileExistsError:
            tmp.unlink(missing_ok=True)
            raise JetxError(f"{path.parent}: a run already exists there (use --resume, or another --run)")
        except OSError:  # no hard links on this file system: a plain rename, checked just before
            if path.exists():
                tmp.unlink(missing_ok=True)
                raise JetxError(f"{path.parent}: a run already exists there (use --resume, or another --run)")
            os.replace(tmp, path)
        tmp.unlink(missing_ok=True)
        conn = sqlite3.connect(path, isolation_level=None, timeout=30.0)
        store = cls(conn, path, readonly=False)
        store._configure()
        return store

    @classmethod
    def open(cls, run: str | Path, readonly: bool = True) -> "RunStore":
        """Open an existing run (its folder or its run.sqlite); JetxError if it is not a jetx run."""
        path = store_path(run)
        try:
            exists = path.exists()
        except OSError:
            exists = False
        if not exists:
            raise JetxError(f"{run}: no such run (expected {path})")
        if not path.is_file():
            raise JetxError(f"{path}: not a jetx run store (not a file)")
        try:
            with open(path, "rb") as fh:
                header = fh.read(16)
        except OSError as exc:
            raise JetxError(f"{path}: cannot read the run store ({exc.strerror})") from None
        if header != b"SQLite format 3\x00":
            raise JetxError(f"{path}: not a jetx run store (not an SQLite file)")
        try:
            if readonly:
                conn = sqlite3.connect(sqlite_readonly_uri(path), uri=True, isolation_level=None, timeout=30.0)
            else:
                conn = sqlite3.connect(path, isolation_level=None, timeout=30.0)
            store = cls(conn, path, readonly)
            if not readonly:
                store._configure()
            schema = store.get_meta("schema")
            version = store.get_meta("schema_version")
        except sqlite3.DatabaseError as exc:
            raise JetxError(f"{path}: not a jetx run store ({exc})")
        try:
            if schema != SCHEMA:
                raise JetxError(f"{path}: not a jetx run store (an SQLite file of something else)")
            if version is None or not version.isdigit() or int(version) < 1:
                raise JetxError(f"{path}: run store schema version {version!r} is not a version number "
                                f"(this jetx reads versions 1..{SCHEMA_VERSION})")
            if int(version) > SCHEMA_VERSION:
                raise JetxError(
                    f"{path}: run store schema version {version} is newer than this jetx supports "
                    f"({SCHEMA_VERSION}); upgrade jetx"
                )
            store.check()
        except sqlite3.DatabaseError as exc:
            store.close()
            raise JetxError(f"{path}: damaged run store ({exc})") from None
        except BaseException:
            store.close()
            raise
        return store

    def check(self) -> None:
        """JetxError (one line) unless the store's contents can be read: the configuration and versions
        are JSON objects, every stored array decodes (its .npy header matches its size, no pickles) and
        every preference names stored trajectories. Run by `open`; reads blob headers only."""
        where = self.path
        for key in ("config", "versions"):
            value = self.get_meta(key, {})
            if not isinstance(value, dict):
                raise JetxError(f"{where}: meta '{key}' is damaged (not a JSON object)")
        columns = ("states", "actions", "features", "oracle_rewards", "leaf_ids")
        sql = ", ".join(f"substr({c}, 1, 512), length({c})" for c in columns)
        for row in self._conn.execute(f"SELECT id, {sql} FROM trajectories ORDER BY id"):
            for k, col in enumerate(columns):
                head, length = row[1 + 2 * k], row[2 + 2 * k]
                if head is None:
                    if col in ("oracle_rewards", "leaf_ids"):
                        continue
                    raise JetxError(f"{where}: trajectory {row[0]} has no {col}")
                problem = _blob_header_problem(bytes(head), int(length))
                if problem is not None:
                    raise JetxError(f"{where}: trajectory {row[0]} {col} is damaged ({problem})")
        bad = self._conn.execute(
            "SELECT id, a, b FROM preferences WHERE a NOT IN (SELECT id FROM trajectories) "
            "OR b NOT IN (SELECT id FROM trajectories) ORDER BY id LIMIT 1").fetchone()
        if bad is not None:
            raise JetxError(f"{where}: preference {bad[0]} names trajectory "
                            f"{bad[1] if bad[1] not in self.trajectory_ids() else bad[2]}, which is not stored")

    def _configure(self) -> None:
        self._conn.execute("PRAGMA journal_mode=WAL")
        self._conn.execute("PRAGMA synchronous=NORMAL")
        self._conn.execute("PRAGMA foreign_keys=ON")

    def close(self) -> None:
        """Close the connection."""
        self._conn.close()

    def __enter__(self) -> "RunStore":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @contextmanager
    def transaction(self) -> Iterator["RunStore"]:
        """Group writes into one atomic transaction (nested calls join the outer one)."""
        if self.readonly:
            raise JetxError(f"{self.path}: opened read-only")
        if self._in_transaction:
            yield self
            return
        try:
            self._conn.execute("BEGIN IMMEDIATE")
            self._in_transaction = True
            try:
                yield self
            except BaseException:
                with suppress(sqlite3.Error):
                    self._conn.execute("ROLLBACK")
                raise
            else:
                try:
                    self._conn.execute("COMMIT")
                except sqlite3.Error:
                    with suppress(sqlite3.Error):
                        self._conn.execute("ROLLBACK")
                    raise
        except sqlite3.OperationalError as exc:
            # Disk full, an I/O error or a lock held too long: SQLite has rolled this transaction back,
            # so the store holds everything up to the last one that committed.
            raise JetxError(f"{self.path}: cannot write the run store ({_first_line(exc)}); it keeps everything "
                            "up to the last completed write") from None
        finally:
            self._in_transaction = False

    # -- meta ----------------------------------------------------------------------------------------

    def _put_meta(self, key: str, value: str) -> None:
        self._conn.execute("INSERT OR REPLACE INTO meta(key, value) VALUES (?, ?)", (key, value))

    def set_meta(self, key: str, value: Any) -> None:
        """Store a JSON-serialisable value under `key` (joins an open transaction)."""
        with self.transaction():
            self._put_meta(key, json.dumps(value))

    def get_meta(self, key: str, default: Any = None) -> Any:
        """Raw text for the built-in keys, decoded JSON for keys written with `set_meta`."""
        row = self._conn.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        if row is None:
            return default
        if key in ("schema", "schema_version", "created", "status"):
            return row[0]
        return _loads(row[0], f"{self.path}: meta '{key}'")

    @property
    def config(self) -> dict[str, Any]:
        """The run's configuration as given to `create`."""
        return self.get_meta("config", {})

    @property
    def versions(self) -> dict[str, str]:
        """Library versions recorded when the run was created."""
        return self.get_meta("versions", {})

    @property
    def status(self) -> str:
        """'created', 'running', 'finished' (written by the online loop)."""
        return self.get_meta("status", "created")

    def set_status(self, status: str) -> None:
        """Record the run's state."""
        with self.transaction():
            self._put_meta("status", status)

    # -- trajectories --------------------------------------------------------------------------------

    def add_trajectory(
        self, traj: Trajectory, episode: int | None = None, leaf_ids: np.ndarray | None = None,
        traj_id: int | None = None,
    ) -> int:
        """Insert a trajectory; returns its id (the next integer unless `traj_id` is given)."""
        info = {k: v for k, v in traj.info.items() if k not in ("id", "episode", "leaf_ids")}
        with self.transaction():
            if traj_id is None:  # ids count from 0 in insertion (episode) order
                traj_id = self._conn.execute("SELECT COALESCE(MAX(id) + 1, 0) FROM trajectories").fetchone()[0]
            cur = self._conn.execute(
                "INSERT INTO trajectories(id, episode, task, seed, policy, length, end_reason, "
                "oracle_return, states, actions, features, oracle_rewards, leaf_ids, info, created) "
                "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    traj_id, episode, traj.task, traj.seed, info.get("policy"), traj.length,
                    traj.end_reason, traj.oracle_return, _to_blob(traj.states), _to_blob(traj.actions),
                    _to_blob(traj.features), _to_blob(traj.oracle_rewards),
                    None if leaf_ids is None else _to_blob(np.asarray(leaf_ids, dtype=np.int64)),
                    json.dumps(info), time.time(),
                ),
            )
        return int(cur.lastrowid)

    def trajectory_ids(self) -> list[int]:
        """All trajectory ids in id (episode) order."""
        return [r[0] for r in self._conn.execute("SELECT id FROM trajectories ORDER BY id")]

    def n_trajectories(self) -> int:
        """Number of stored trajectories."""
        return int(self._conn.execute("SELECT COUNT(*) FROM trajectories").fetchone()[0])

    def trajectory(self, traj_id: int) -> Trajectory:
        """One trajectory, with info['id'], info['episode'] and info['leaf_ids'] (array or None)."""
        row = self._conn.execute(
            "SELECT id, episode, task, seed, end_reason, states, actions, features, oracle_rewards, "
            "leaf_ids, info FROM trajectories WHERE id = ?", (int(traj_id),),
        ).fetchone()
        if row is None:
            ids = self.trajectory_ids()
            valid = f"0..{ids[-1]}" if ids else "none yet"
            raise JetxError(f"trajectory {traj_id} does not exist in {self.path.parent} (valid: {valid})")
        what = f"{self.path}: trajectory {row[0]}"
        info = _loads(row[10] or "{}", f"{what} info")
        if not isinstance(info, dict):
            raise JetxError(f"{what} info is damaged (not a JSON object)")
        info.update(id=row[0], episode=row[1], leaf_ids=_from_blob(row[9], f"{what} leaf_ids"))
        return Trajectory(
            task=row[2], states=_from_blob(row[5], f"{what} states"), actions=_from_blob(row[6], f"{what} actions"),
            features=_from_blob(row[7], f"{what} features"),
            oracle_rewards=_from_blob(row[8], f"{what} oracle_rewards"), seed=row[3], end_reason=row[4], info=info,
        )

    def trajectories(self) -> list[Trajectory]:
        """Every trajectory, in id order."""
        return [self.trajectory(i) for i in self.trajectory_ids()]

    def features(self, ids: list[int] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Stacked features and trajectory ids: (X [n_steps, F], traj [n_steps]) in id order."""
        rows = self._conn.execute("SELECT id, features FROM trajectories ORDER BY id").fetchall()
        wanted = None if ids is None else set(int(i) for i in ids)
        feats, owners = [], []
        for tid, blob in rows:
            if wanted is not None and tid not in wanted:
                continue
            f = _from_blob(blob, f"{self.path}: trajectory {tid} features")
            feats.append(f)
            owners.append(np.full(f.shape[0], tid, dtype=np.int64))
        if not feats:
            return np.zeros((0, 0)), np.zeros(0, dtype=np.int64)
        return np.concatenate(feats), np.concatenate(owners)

    def oracle_rewards(self) -> tuple[np.ndarray, np.ndarray]:
        """Stacked per-step oracle rewards and trajectory ids, aligned with `features()`."""
        rows = self._conn.execute("SELECT id, oracle_rewards FROM trajectories ORDER BY id").fetchall()
        vals = [_from_blob(b, f"{self.path}: trajectory {tid} oracle_rewards") for tid, b in rows]
        owners = [np.full(v.shape[0], tid, dtype=np.int64) for (tid, _), v in zip(rows, vals)]
        if not vals:
            return np.zeros(0), np.zeros(0, dtype=np.int64)
        return np.concatenate(vals), np.concatenate(owners)

    # -- preferences ---------------------------------------------------------------------------------

    def add_preference(
        self, a: int, b: int, p: float, annotator: str, episode: int | None = None,
        time_spent_s: float | None = None, confidence: float | None = None,
    ) -> int:
        """Insert one preference; JetxError for a self-pair, p outside [0, 1] or a repeated pair."""
        if int(a) == int(b):
            raise JetxError(f"preference compares trajectory {a} with itself")
        if not 0.0 <= float(p) <= 1.0:
            raise JetxError(f"preference p = {p} is outside [0, 1]")
        try:
            with self.transaction():
                # One answer per unordered pair and annotator: (b, a) is the same question as (a, b).
                if self._conn.execute("SELECT 1 FROM preferences WHERE a = ? AND b = ? AND annotator IS ?",
                                      (int(b), int(a), annotator)).fetchone():
                    raise JetxError(f"preference ({a}, {b}) by {annotator!r} rejected: that annotator already "
                                    f"answered the pair as ({b}, {a})")
                cur = self._conn.execute(
                    "INSERT INTO preferences(a, b, p, annotator, episode, created, time_spent_s, confidence) "
                    "VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                    (int(a), int(b), float(p), annotator, episode, time.time(), time_spent_s, confidence),
                )
        except sqlite3.IntegrityError as exc:
            raise JetxError(f"preference ({a}, {b}) by {annotator} rejected: {exc}")
        return int(cur.lastrowid)

    def delete_preference(self, pref_id: int) -> None:
        """Remove one preference (undo of a human answer)."""
        with self.transaction():
            self._conn.execute("DELETE FROM preferences WHERE id = ?", (int(pref_id),))

    def preferences(self, annotator: str | None = None) -> Preferences:
        """All preferences in order of arrival, optionally only one annotator's."""
        sql = "SELECT id, a, b, p, annotator, episode, created FROM preferences"
        args: tuple = ()
        if annotator is not None:
            sql += " WHERE annotator = ?"
            args = (annotator,)
        rows = self._conn.execute(sql + " ORDER BY id", args).fetchall()
        return Preferences(
            id=np.array([r[0] for r in rows], dtype=np.int64),
            a=np.array([r[1] for r in rows], dtype=np.int64),
            b=np.array([r[2] for r in rows], dtype=np.int64),
            p=np.array([r[3] for r in rows], dtype=np.float64),
            annotator=[r[4] for r in rows],
            episode=np.array([-1 if r[5] is None else r[5] for r in rows], dtype=np.int64),
            created=np.array([r[6] for r in rows], dtype=np.float64),
        )

    # -- reward-model updates ------------------------------------------------------------------------

    def add_update(
        self, episode: int | None, model_kind: str, *, tree: RewardTree | None = None,
        model_blob: bytes | None = None, loss_01: float | None = None, loss_nll: float | None = None,
        fit_s: float | None = None, info: dict[str, Any] | None = None,
    ) -> int:
        """Record a reward-model update; returns its number (1, 2, ...)."""
        with self.transaction():
            cur = self._conn.execute(
                "INSERT INTO updates(episode, model_kind, model_json, model_blob, n_leaves, loss_01, "
                "loss_nll, fit_s, info, created) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    episode, model_kind, None if tree is None else tree.to_json(), model_blob,
                    None if tree is None else tree.n_leaves, loss_01, loss_nll, fit_s,
                    json.dumps(info or {}), time.time(),
                ),
            )
        return int(cur.lastrowid)

    @property
    def n_updates(self) -> int:
        """Number of reward-model updates stored."""
        return int(self._conn.execute("SELECT COUNT(*) FROM updates").fetchone()[0])

    def update(self, number: int | None = None) -> Update:
        """Update `number` (1-based; default the last); JetxError listing the valid range."""
        n = self.n_updates
        if n == 0:
            raise JetxError(f"{self.path.parent}: the run has no reward-model updates yet")
        number = n if number is None else int(number)
        if not 1 <= number <= n:
            raise JetxError(f"update {number} does not exist in {self.path.parent}: valid updates are 1..{n}")
        row = self._conn.execute(
            "SELECT id, episode, model_kind, model_json, model_blob, n_leaves, loss_01, loss_nll, "
            "fit_s, info FROM updates ORDER BY id LIMIT 1 OFFSET ?", (number - 1,),
        ).fetchone()
        return Update(number, row[1], row[2], row[3], row[4], row[5], row[6], row[7], row[8],
                      _loads(row[9] or "{}", f"{self.path}: update {number} info"))

    def reward_tree(self, update: int | None = None) -> RewardTree:
        """The reward tree of an update (default the last); JetxError for runs without trees."""
        up, tree = self.tree_for(update, required=True)
        assert tree is not None
        return tree

    def tree_for(self, update: int | None = None, required: bool = False) -> tuple[Update | None, RewardTree | None]:
        """(update, its reward tree) for `update` (default the last), as every reader of runs picks it.

        With `required` False and no update asked for, a run without updates gives (None, None) and a
        last update that is not a tree (an NN run) gives (that update, None); otherwise JetxError: no
        updates yet, an update out of range (listing the valid ones), or an update that is not a tree.
        """
        if self.n_updates == 0 and update is None and not required:
            return None, None
        up = self.update(update)
        if up.model_json is None:
            if update is None and not required:
                return up, None
            raise JetxError(f"{self.path.parent}: update {up.number} is a '{up.model_kind}' model, which has no "
                            "rules to explain (not a reward tree; train with --model tree, tree-var, tree-var-01 or tree-jetx)")
        return up, RewardTree.from_json(up.model_json, source=f"{self.path} update {up.number}")

    # -- metrics -------------------------------------------------------------------------------------

    def put_metrics(self, episode: int, data: dict[str, Any]) -> None:
        """Store (or replace) the metrics of one episode."""
        with self.transaction():
            self._conn.execute(
                "INSERT OR REPLACE INTO metrics(episode, data) VALUES (?, ?)",
                (int(episode), json.dumps(data)),
            )

    def metrics(self) -> list[dict[str, Any]]:
        """Per-episode metrics in episode order, each with its 'episode' key."""
        rows = self._conn.execute("SELECT episode, data FROM metrics ORDER BY episode").fetchall()
        return [{"episode": ep, **_loads(data, f"{self.path}: metrics of episode {ep}")} for ep, data in rows]

    # -- artifacts -----------------------------------------------------------------------------------

    def _has_table(self, name: str) -> bool:
        row = self._conn.execute("SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = ?", (name,)).fetchone()
        return row is not None

    def put_artifact(self, name: str, data: bytes, info: dict[str, Any] | None = None) -> None:
        """Store (or replace) a named blob with JSON `info` (joins an open transaction)."""
        with self.transaction():
            self._conn.execute(_ARTIFACTS_DDL)
            self._conn.execute(
                "INSERT OR REPLACE INTO artifacts(name, data, info, created) VALUES (?, ?, ?, ?)",
                (name, sqlite3.Binary(data), json.dumps(info or {}), time.time()),
            )

    def artifact(self, name: str) -> tuple[bytes, dict[str, Any]] | None:
        """(data, info) of a named blob, or None if the run has none by that name."""
        if not self._has_table("artifacts"):
            return None
        row = self._conn.execute("SELECT data, info FROM artifacts WHERE name = ?", (name,)).fetchone()
        if row is None:
            return None
        return bytes(row[0]), _loads(row[1] or "{}", f"{self.path}: artifact {name!r} info")

    def artifact_names(self) -> list[str]:
        """Names of all stored blobs, sorted."""
        if not self._has_table("artifacts"):
            return []
        return [r[0] for r in self._conn.execute("SELECT name FROM artifacts ORDER BY name")]

    def delete_artifact(self, name: str) -> bool:
        """Remove a named blob (joins an open transaction); whether there was one."""
        if not self._has_table("artifacts"):
            return False
        with self.transaction():
            cur = self._conn.execute("DELETE FROM artifacts WHERE name = ?", (name,))
        return cur.rowcount > 0

    # -- loop bookkeeping ----------------------------------------------------------------------------

    def online_episodes(self) -> list[int]:
        """Episode numbers of the stored online trajectories, ascending."""
        rows = self._conn.execute(
            "SELECT episode FROM trajectories WHERE episode IS NOT NULL ORDER BY episode").fetchall()
        return [int(r[0]) for r in rows]

    def n_preferences(self) -> int:
        """Number of stored preferences."""
        return int(self._conn.execute("SELECT COUNT(*) FROM preferences").fetchone()[0])

    def n_metrics(self) -> int:
        """Number of episodes with stored metrics."""
        return int(self._conn.execute("SELECT COUNT(*) FROM metrics").fetchone()[0])

    def last_metrics(self) -> dict[str, Any] | None:
        """The latest episode's metrics (with 'episode'), or None."""
        row = self._conn.execute("SELECT episode, data FROM metrics ORDER BY episode DESC LIMIT 1").fetchone()
        return None if row is None else {"episode": row[0], **_loads(row[1], f"{self.path}: metrics of episode {row[0]}")}
