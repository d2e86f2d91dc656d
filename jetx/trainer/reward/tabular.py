"""Trajectories and preferences as CSV / Parquet files, and fitting and scoring them (`jetx fit`, `jetx score`).

File formats (see docs/reward-trees.md):

* **trajectories**: one row per timestep (transition) with columns ``traj`` (integer trajectory id >= 0),
  ``t`` (number ordering the steps of a trajectory) and one numeric column per feature. The features are
  all other numeric columns in file order, or those named with ``--features``. Rows may come in any
  order; each (traj, t) pair must be unique. Purely textual columns are ignored (and reported). A
  missing value (empty, NA, NaN) is refused in any column a reader uses, except that a feature column
  with no value at all is left out of the default selection (`TrajectoryTable.empty`, e.g. ``thrust`` of
  a recording without a Throttle) and a tree's reader (`tree_trajectories`) takes missing values in the
  columns the tree never reads.
* **preferences**: one row per comparison with columns ``a``, ``b`` (trajectory ids) and ``p`` (probability
  that a is preferred to b, in [0, 1]; 1 = a better, 0 = b better, 0.5 = tie), optionally ``annotator``.
  The same (a, b, annotator) may appear only once.

Every problem is a `JetxError` naming the file, the row (1-based data row; CSV line = row + 1) and the
problem, which the CLI prints as one line with exit code 2.
"""

from __future__ import annotations

import csv
import io
import warnings
from dataclasses import dataclass, field
from decimal import Decimal
from pathlib import Path
from typing import Any, Collection, Sequence

import numpy as np

from jetx.errors import JetxError
from jetx.fs import atomic_output, check_output_path, describe_os_error, write_text_atomic
from jetx.limits import (ID_MAX, ID_MIN, MAX_PARQUET_FOOTER_BYTES, MAX_PARQUET_ROW_GROUPS, MAX_TABLE_BYTES,
                         MAX_TABLE_COLUMNS, MAX_TABLE_ROWS, check_feature_name, check_seed)

_PARQUET_SUFFIXES = (".parquet", ".pq")
_CSV_SUFFIXES = (".csv",)


@dataclass
class TrajectoryTable:
    """Trajectories read from a file, in the arrays of the trajectory-data contract.

    Attributes:
        X: [n_steps, F] features, rows sorted by (traj, t).
        traj: [n_steps] trajectory ids.
        t: [n_steps] the step column as read (int or float).
        feature_names: the F feature column names.
        ignored: textual columns that were not used.
        source: the file name, for messages.
        empty: numeric columns with no value at all, left out of the default feature selection.
    """

    X: np.ndarray
    traj: np.ndarray
    t: np.ndarray
    feature_names: list[str]
    ignored: list[str] = field(default_factory=list)
    source: str = ""
    empty: list[str] = field(default_factory=list)

    def empty_note(self) -> str | None:
        """One line naming the columns left out for having no values (None when there are none)."""
        if not self.empty:
            return None
        return (f"{self.source}: {', '.join(repr(n) for n in self.empty)} "
                f"{'has' if len(self.empty) == 1 else 'have'} no values (all missing); left out of the features")


@dataclass
class PreferenceTable:
    """Preferences read from a file: aligned arrays a, b, p and the annotator names."""

    a: np.ndarray
    b: np.ndarray
    p: np.ndarray
    annotator: list[str]
    source: str = ""

    def __len__(self) -> int:
        return int(self.a.shape[0])


# -------------------------------------------------------------------------------------------------
# reading
# -------------------------------------------------------------------------------------------------


def _one_line(text: str, limit: int = 160) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _csv_shape_problem(path: Path) -> str | None:
    """The first line whose field count differs from the header's, as a message (None if none)."""
    try:
        with open(path, newline="", encoding="utf-8", errors="replace") as fh:
            reader = csv.reader(fh)
            header = next(reader, None)
            if header is None:
                return "the file is empty"
            for row in reader:
                if row and len(row) != len(header):
                    return f"line {reader.line_num}: {len(row)} fields where the header has {len(header)}"
    except csv.Error as exc:
        return f"not readable as CSV ({exc})"
    return None


def _check_csv_size(path: Path) -> None:
    """Refuse a CSV file over MAX_TABLE_BYTES, or with more lines than MAX_TABLE_ROWS + 1, before parsing
    it (a line is at least one byte, a row of int64 ids eight: the line count bounds the memory)."""
    size = path.stat().st_size
    if size > MAX_TABLE_BYTES:
        raise JetxError(f"{path}: {size} bytes of CSV (at most {MAX_TABLE_BYTES})")
    lines = 0
    with open(path, "rb") as fh:
        while chunk := fh.read(1 << 24):
            lines += chunk.count(b"\n")
            if lines > MAX_TABLE_ROWS + 1:
                raise JetxError(f"{path}: more than {MAX_TABLE_ROWS} rows (the most one input file may hold)")


def _check_parquet_metadata(path: Path, size: int) -> None:
    """Refuse a Parquet file whose footer, row groups, rows, columns or uncompressed size exceed the bounds
    of jetx.limits, from its metadata alone (before any column is read)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    with open(path, "rb") as fh:
        fh.seek(max(size - 8, 0))
        tail = fh.read(8)
    if len(tail) < 8 or tail[4:] != b"PAR1":
        raise JetxError(f"{path}: unreadable Parquet file (no PAR1 footer)")
    footer = int.from_bytes(tail[:4], "little")
    if footer > min(MAX_PARQUET_FOOTER_BYTES, size):
        raise JetxError(f"{path}: a Parquet footer of {footer} bytes (at most {MAX_PARQUET_FOOTER_BYTES})")
    try:
        meta = pq.ParquetFile(path).metadata
    except (pa.ArrowException, OSError) as exc:
        raise JetxError(f"{path}: unreadable Parquet file ({_one_line(exc)})") from None
    if meta.num_row_groups > MAX_PARQUET_ROW_GROUPS:
        raise JetxError(f"{path}: {meta.num_row_groups} Parquet row groups (at most {MAX_PARQUET_ROW_GROUPS})")
    if meta.num_columns > MAX_TABLE_COLUMNS:
        raise JetxError(f"{path}: {meta.num_columns} columns (at most {MAX_TABLE_COLUMNS})")
    if meta.num_rows > MAX_TABLE_ROWS:
        raise JetxError(f"{path}: {meta.num_rows} rows (at most {MAX_TABLE_ROWS})")
    groups = [meta.row_group(i) for i in range(meta.num_row_groups)]
    if sum(g.num_rows for g in groups) > MAX_TABLE_ROWS:
        raise JetxError(f"{path}: its row groups hold more than {MAX_TABLE_ROWS} rows")
    unpacked = sum(max(g.total_byte_size, 0) for g in groups)
    if unpacked > MAX_TABLE_BYTES:
        raise JetxError(f"{path}: {unpacked} bytes of data once uncompressed (at most {MAX_TABLE_BYTES})")


def _column_names(table: Any, source: str | Path) -> list[str]:
    """The table's column names, each a bounded, valid feature name; JetxError naming `source` otherwise."""
    try:
        names = list(table.column_names)
    except UnicodeDecodeError as exc:
        raise JetxError(f"{source}: the column names are not UTF-8 text (byte {exc.object[exc.start:exc.start + 1]!r} "
                        f"in {exc.object[:40]!r})") from None
    if len(names) > MAX_TABLE_COLUMNS:
        raise JetxError(f"{source}: {len(names)} columns (at most {MAX_TABLE_COLUMNS})")
    for name in names:
        check_feature_name(name, str(source))
    return names


def _names_text(names: Sequence[str], limit: int = 20) -> str:
    """Column names for a message: the first `limit`, then how many more."""
    shown = ", ".join(names[:limit])
    return shown + (f", ... ({len(names)} in all)" if len(names) > limit else "")


def read_table(path: str | Path, id_columns: Sequence[str] = ("traj",)) -> Any:
    """Read a CSV or Parquet file into a pyarrow Table; JetxError if it is neither, is unreadable or is
    over the bounds of jetx.limits (size, rows, columns, column names).

    The `id_columns` of a CSV file (trajectory ids: ``traj``, or a preferences file's ``a`` and ``b``) are
    read as text, so that `_id_column` converts them to int64 exactly (pyarrow's type inference would
    turn ids beyond int64 into float64).
    """
    import pyarrow as pa
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    path = Path(path)
    if not path.is_file():
        raise JetxError(f"{path}: no such file")
    try:
        size = path.stat().st_size
        with open(path, "rb") as fh:
            head = fh.read(4096)
    except OSError as exc:
        raise JetxError(f"cannot read {describe_os_error(path, exc)}") from None
    suffix = path.suffix.lower()
    is_parquet = head[:4] == b"PAR1"
    if suffix in _PARQUET_SUFFIXES or (is_parquet and suffix not in _CSV_SUFFIXES):
        if not is_parquet:
            raise JetxError(f"{path}: not a Parquet file (no PAR1 magic bytes)")
        _check_parquet_metadata(path, size)
        try:
            table = pq.read_table(path)
        except (pa.ArrowException, OSError) as exc:
            raise JetxError(f"{path}: unreadable Parquet file ({_one_line(exc)})") from None
    else:
        if suffix not in _CSV_SUFFIXES:
            raise JetxError(f"{path}: not a CSV (.csv) or Parquet (.parquet) file")
        if b"\x00" in head or is_parquet:
            raise JetxError(f"{path}: not a CSV file (binary content)")
        _check_csv_size(path)
        try:
            table = pacsv.read_csv(path, convert_options=pacsv.ConvertOptions(
                column_types={name: pa.string() for name in id_columns}))
        except pa.ArrowException as exc:
            where = _csv_shape_problem(path)
            raise JetxError(f"{path}: not a valid CSV file ({where or _one_line(exc)})") from None
    _column_names(table, path)
    if table.num_rows > MAX_TABLE_ROWS:
        raise JetxError(f"{path}: {table.num_rows} rows (at most {MAX_TABLE_ROWS})")
    return table


def _missing_rows(table: Any, name: str) -> np.ndarray:
    """0-based rows of a numeric column whose value is missing (empty, NA or NaN)."""
    import pyarrow as pa
    import pyarrow.compute as pc

    col = table.column(name).combine_chunks()
    missing = np.asarray(pc.is_null(col, nan_is_null=pa.types.is_floating(col.type)))
    return np.flatnonzero(missing)


def _numeric_column(table: Any, name: str, source: str, missing_ok: bool = False) -> np.ndarray:
    """A column as float64, rejecting non-numeric values, and missing ones (empty, NA, NaN) unless
    `missing_ok` (they are then NaN)."""
    import pyarrow as pa

    col = table.column(name).combine_chunks()
    typ = col.type
    if pa.types.is_string(typ) or pa.types.is_large_string(typ):
        values = col.to_pylist()
        for r, v in enumerate(values, start=1):
            try:
                float(v)
            except (TypeError, ValueError):
                shown = "" if v is None else v
                raise JetxError(f"{source} row {r}, column '{name}': {shown!r} is not a number")
        raise JetxError(f"{source}: column '{name}' is not numeric")
    if not (pa.types.is_integer(typ) or pa.types.is_floating(typ) or pa.types.is_boolean(typ)
            or pa.types.is_null(typ)):
        raise JetxError(f"{source}: column '{name}' is not numeric (type {typ})")
    missing = _missing_rows(table, name)
    if len(missing) and not missing_ok:
        raise JetxError(f"{source} row {missing[0] + 1}, column '{name}': missing value (empty, NA or NaN)")
    arr = np.asarray(col.to_numpy(zero_copy_only=False), dtype=np.float64)
    bad = np.flatnonzero(np.isinf(arr))
    if len(bad):
        r = int(bad[0])
        raise JetxError(f"{source} row {r + 1}, column '{name}': value {arr[r]} is not finite")
    return arr


_MISSING_TEXT = frozenset({"", "na", "n/a", "nan", "null", "none", "-nan", "#n/a"})


def _exact_id(text: str) -> int:
    """One id written as text, as an exact int ('7', '+7', '7.0', '7e2'); ValueError if it is not an
    integer, OverflowError if it is far outside int64 (checked before the digits are expanded)."""
    value = Decimal(text.strip())
    if not value.is_finite() or value != value.to_integral_value():
        raise ValueError(text)
    if value.adjusted() > 19:
        raise OverflowError(text)
    return int(value)


def _id_column(table: Any, name: str, source: str) -> np.ndarray:
    """An id column as int64, converted exactly: refuses missing, non-integral and out-of-range values
    (int64: ID_MIN..ID_MAX), and float columns holding ids beyond 2**53, which float64 cannot tell apart."""
    import pyarrow as pa
    import pyarrow.compute as pc

    col = table.column(name).combine_chunks()
    typ = col.type
    where = f"{source} row {{}}, column '{name}'"
    missing = _missing_rows(table, name)
    if len(missing):
        raise JetxError(f"{where.format(missing[0] + 1)}: missing value (empty, NA or NaN)")
    if pa.types.is_string(typ) or pa.types.is_large_string(typ):
        try:
            return np.asarray(pc.cast(col, pa.int64()).to_numpy(zero_copy_only=False), dtype=np.int64)
        except pa.ArrowException:
            pass  # not plain int64 text everywhere: convert one by one, to accept 7.0 and name the bad row
        out = np.empty(len(col), dtype=np.int64)
        for r, text in enumerate(col.to_pylist(), start=1):
            if text.strip().lower() in _MISSING_TEXT:
                raise JetxError(f"{where.format(r)}: missing value (empty, NA or NaN)")
            try:
                value = _exact_id(text)
            except OverflowError:
                value = ID_MAX + 1
            except (ArithmeticError, ValueError):
                raise JetxError(f"{where.format(r)}: {_one_line(text, 60)} is not an integer id") from None
            if not ID_MIN <= value <= ID_MAX:
                raise JetxError(f"{where.format(r)}: id {_one_line(text, 60)} is outside the 64-bit integer range "
                                f"{ID_MIN}..{ID_MAX}")
            out[r - 1] = value
        return out
    if pa.types.is_integer(typ):
        if typ == pa.uint64():
            big = np.flatnonzero(np.asarray(col.to_numpy(zero_copy_only=False)) > np.uint64(ID_MAX))
            if len(big):
                raise JetxError(f"{where.format(int(big[0]) + 1)}: id {col[int(big[0])].as_py()} is outside the "
                                f"64-bit integer range {ID_MIN}..{ID_MAX}")
        return np.asarray(col.to_numpy(zero_copy_only=False)).astype(np.int64)
    arr = _numeric_column(table, name, source)
    frac = np.flatnonzero(arr != np.round(arr))
    if len(frac):
        r = int(frac[0])
        raise JetxError(f"{where.format(r + 1)}: {arr[r]!r} is not an integer id")
    inexact = np.flatnonzero(np.abs(arr) > 2.0**53)
    if len(inexact):
        r = int(inexact[0])
        raise JetxError(f"{where.format(r + 1)}: id {arr[r]:.17g} is stored as a float beyond 2**53, where "
                        "floats cannot tell ids apart; store the ids as integers")
    return arr.astype(np.int64)


def _is_textual(table: Any, name: str) -> bool:
    """A string column none of whose values reads as a number (e.g. a task name): safe to ignore."""
    import pyarrow as pa

    col = table.column(name)
    if not (pa.types.is_string(col.type) or pa.types.is_large_string(col.type)):
        return False
    for v in col.to_pylist():
        if v is None or v == "":
            continue
        try:
            float(v)
            return False
        except ValueError:
            pass
    return True


def load_trajectories(path: str | Path, features: Sequence[str] | None = None) -> TrajectoryTable:
    """Read and validate a trajectories file (see the module docstring); rows sorted by (traj, t)."""
    return trajectories_from_table(read_table(path), str(path), features)


def trajectories_from_table(table: Any, source: str, features: Sequence[str] | None = None,
                            missing_ok: Collection[str] = ()) -> TrajectoryTable:
    """Validate a pyarrow Table of trajectories read from `source` (see `load_trajectories`); the feature
    columns in `missing_ok` may have missing values (NaN in X)."""
    names = _column_names(table, source)
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise JetxError(f"{source}: column '{dup}' appears twice")
    for required in ("traj", "t"):
        if required not in names:
            raise JetxError(f"{source}: no '{required}' column (columns: {_names_text(names)})")
    if table.num_rows == 0:
        raise JetxError(f"{source}: no rows")
    traj = _id_column(table, "traj", source)
    neg = np.flatnonzero(traj < 0)
    if len(neg):
        raise JetxError(f"{source} row {neg[0] + 1}, column 'traj': id {traj[neg[0]]} is negative")
    t_col = _numeric_column(table, "t", source)
    ignored: list[str] = []
    empty: list[str] = []
    if features is None:
        feat_names = []
        for n in names:
            if n in ("traj", "t"):
                continue
            if _is_textual(table, n):
                ignored.append(n)
            elif len(_missing_rows(table, n)) == table.num_rows:
                empty.append(n)
            else:
                feat_names.append(n)
        if not feat_names:
            raise JetxError(f"{source}: no numeric feature columns besides 'traj' and 't'"
                            + (f" with values ({', '.join(empty)} have none)" if empty else ""))
    else:
        feat_names = [str(f).strip() for f in features if str(f).strip()]
        if not feat_names:
            raise JetxError("--features names no columns")
        missing = [f for f in feat_names if f not in names]
        if missing:
            raise JetxError(f"{source}: no feature column(s) {', '.join(repr(m) for m in missing)} "
                            f"(columns: {_names_text(names)})")
        if len(set(feat_names)) != len(feat_names):
            raise JetxError("--features names a column twice")
        if "traj" in feat_names or "t" in feat_names:
            raise JetxError("--features cannot include the 'traj' or 't' column")
        blank = [f for f in feat_names if f not in missing_ok and len(_missing_rows(table, f)) == table.num_rows]
        if blank:
            raise JetxError(f"{source}: column '{blank[0]}' has no values (all missing); leave it out of --features")
    X = np.column_stack([_numeric_column(table, n, source, missing_ok=n in missing_ok) for n in feat_names])
    # sort by (traj, t), keeping file row numbers for messages
    order = np.lexsort((t_col, traj))
    st, tt = traj[order], t_col[order]
    dup = np.flatnonzero((st[1:] == st[:-1]) & (tt[1:] == tt[:-1]))
    if len(dup):
        r1, r2 = sorted((int(order[dup[0]]) + 1, int(order[dup[0] + 1]) + 1))
        raise JetxError(f"{source} row {r2}: duplicate of row {r1} (traj {st[dup[0]]}, t {tt[dup[0]]:g})")
    t_out = tt.astype(np.int64) if np.all(tt == np.round(tt)) else tt
    return TrajectoryTable(X[order], st, t_out, feat_names, ignored, source, empty)


def load_preferences(
    path: str | Path, known: np.ndarray | None = None, known_source: str = "", allow_empty: bool = False
) -> PreferenceTable:
    """Read and validate a preferences file; `known` trajectory ids make unknown ids an error.

    `allow_empty` accepts a file with no rows (an empty file, or only a header) as no preferences.
    """
    import pyarrow as pa

    source = str(path)
    empty = PreferenceTable(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0), [], source)
    if allow_empty and Path(path).is_file() and Path(path).stat().st_size == 0:
        return empty
    table = read_table(path, id_columns=("a", "b"))
    names = list(table.column_names)
    if allow_empty and table.num_rows == 0:
        return empty
    for required in ("a", "b", "p"):
        if required not in names:
            raise JetxError(f"{source}: no '{required}' column (columns: {_names_text(names)})")
    if table.num_rows == 0:
        raise JetxError(f"{source}: no preferences (the file has a header but no rows)")
    a = _id_column(table, "a", source)
    b = _id_column(table, "b", source)
    p = _numeric_column(table, "p", source)
    if "annotator" in names:
        col = table.column("annotator")
        annot = ["" if v is None else str(v) for v in col.to_pylist()]
        if not (pa.types.is_string(col.type) or pa.types.is_large_string(col.type)):
            annot = [str(v) for v in annot]
    else:
        annot = [""] * len(a)
    bad = np.flatnonzero((p < 0) | (p > 1))
    if len(bad):
        raise JetxError(f"{source} row {bad[0] + 1}, column 'p': {p[bad[0]]:g} is outside [0, 1]")
    same = np.flatnonzero(a == b)
    if len(same):
        raise JetxError(f"{source} row {same[0] + 1}: compares trajectory {a[same[0]]} with itself")
    if known is not None:
        for name, ids in (("a", a), ("b", b)):
            unknown = np.flatnonzero(~np.isin(ids, known))
            if len(unknown):
                r = int(unknown[0])
                where = f" in {known_source}" if known_source else ""
                raise JetxError(f"{source} row {r + 1}, column '{name}': trajectory {ids[r]} is not{where}")
    seen: dict[tuple[int, int, str], int] = {}
    for r, key in enumerate(zip(a.tolist(), b.tolist(), annot), start=1):
        if key in seen:
            raise JetxError(f"{source} row {r}: duplicate of row {seen[key]} (a {key[0]}, b {key[1]}"
                            + (f", annotator {key[2]!r})" if key[2] else ")"))
        seen[key] = r
    return PreferenceTable(a, b, p, annot, source)


# -------------------------------------------------------------------------------------------------
# writing
# -------------------------------------------------------------------------------------------------


OUTPUT_SUFFIXES = _CSV_SUFFIXES + _PARQUET_SUFFIXES  # what `write_rows` can write, by file name


def check_table_output(out: str | Path) -> Path:
    """`out` as a table output: a .csv, .parquet or .pq file in an existing folder; JetxError otherwise
    (never CSV under a misleading suffix), checked before any work is done."""
    if Path(out).suffix.lower() not in OUTPUT_SUFFIXES:
        raise JetxError(f"{out}: unknown output format {Path(out).suffix or '(no suffix)'!r}; "
                        f"write one of {', '.join(OUTPUT_SUFFIXES)}")
    return check_output_path(out)


def rows_csv(columns: dict[str, np.ndarray]) -> str:
    """Columns as CSV text with a header row; floats in their shortest round-trip form."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(list(columns))
    cols = [np.asarray(v).tolist() for v in columns.values()]  # Python floats: shortest round-trip repr
    writer.writerows(zip(*cols))
    return buf.getvalue()


def write_rows(columns: dict[str, np.ndarray], out: str | Path) -> None:
    """Write columns to `out` as CSV or, for a .parquet / .pq name, as Parquet (`rows_csv` gives the CSV
    text, for a command that prints it).

    The file is written atomically (`jetx.fs`): a write that fails leaves any previous file as it was.
    Any other file name is refused (JetxError) rather than written as CSV under a misleading suffix.
    """
    check_table_output(out)
    if Path(out).suffix.lower() in _PARQUET_SUFFIXES:
        import pyarrow as pa
        import pyarrow.parquet as pq

        with atomic_output(out) as tmp:
            try:
                pq.write_table(pa.table({k: np.asarray(v) for k, v in columns.items()}), tmp)
            except pa.ArrowException as exc:
                raise JetxError(f"cannot write {out}: {_one_line(exc)}") from None
        return
    write_text_atomic(out, rows_csv(columns))


# -------------------------------------------------------------------------------------------------
# fitting and scoring files
# -------------------------------------------------------------------------------------------------


def feature_list(features: str | None) -> list[str] | None:
    """The names of a comma-separated ``--features`` value (None: not given)."""
    return None if features is None else [f.strip() for f in features.split(",") if f.strip()]


def by_annotator(prefs: PreferenceTable, annotator: str) -> PreferenceTable:
    """Only `annotator`'s preferences; JetxError naming the annotators present if there are none."""
    keep = np.array([n == annotator for n in prefs.annotator], dtype=bool)
    if not keep.any():
        present = sorted({n for n in prefs.annotator if n})
        raise JetxError(f"{prefs.source}: no preferences by annotator {annotator!r} ("
                        + (f"annotators: {', '.join(present)})" if present else "the file has no annotator column)"))
    return PreferenceTable(prefs.a[keep], prefs.b[keep], prefs.p[keep],
                           [n for n, k in zip(prefs.annotator, keep) if k], prefs.source)


@dataclass
class FitResult:
    """A tree fitted to files: the tree, the fit's warnings and the trajectories read."""

    tree: Any
    notes: list[str]
    trajectories: TrajectoryTable


def fit_files(trajectories: str | Path, preferences: str | Path, recipe: Any, features: str | None = None,
              seed: int = 0, annotator: str | None = None) -> FitResult:
    """Fit a reward tree of `recipe` (`jetx.trainer.reward.recipes`) to a trajectories file and a
    preferences file.

    `annotator` keeps only that annotator's preferences (one expert's tree). The fit's inputs go into
    `tree.fit_info["inputs"]`.
    """
    from jetx.trainer.reward.fit import TreeFitWarning, fit_reward_tree

    check_seed(seed)
    trajs = load_trajectories(trajectories, feature_list(features))
    prefs = load_preferences(preferences, known=np.unique(trajs.traj), known_source=str(trajectories))
    if annotator is not None:
        prefs = by_annotator(prefs, annotator)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", TreeFitWarning)
        tree = fit_reward_tree(trajs.X, trajs.traj, prefs, recipe, feature_names=trajs.feature_names, rng=seed)
    notes = [str(w.message) for w in caught if issubclass(w.category, TreeFitWarning)]
    tree.fit_info["inputs"] = {"trajectories": str(trajectories), "preferences": str(preferences),
                               "ignored_columns": trajs.ignored, "annotator": annotator}
    return FitResult(tree, notes, trajs)


def score_rows(tree: Any, trajs: TrajectoryTable, per_step: bool = False) -> dict[str, np.ndarray]:
    """Scores of every trajectory (traj, return) or every step (traj, t, leaf, reward)."""
    if per_step:
        return {"traj": trajs.traj, "t": trajs.t, "leaf": tree.apply(trajs.X), "reward": tree.predict(trajs.X)}
    ids, returns = tree.returns(trajs.X, trajs.traj)
    return {"traj": ids, "return": returns}


def score_file(tree: Any, tree_source: str, trajectories: str | Path, per_step: bool = False) -> dict[str, np.ndarray]:
    """`score_rows` of a trajectories file, read with the tree's feature columns (JetxError naming any
    the file lacks)."""
    table = read_table(trajectories)
    missing = [n for n in tree.feature_names if n not in table.column_names]
    if missing:
        raise JetxError(f"{trajectories}: no column(s) {', '.join(repr(m) for m in missing)} that the tree "
                        f"{tree_source} uses as features")
    return score_rows(tree, tree_trajectories(table, str(trajectories), tree, tree_source), per_step)


def tree_trajectories(table: Any, source: str, tree: Any, tree_source: str,
                      extra: Sequence[str] = ()) -> TrajectoryTable:
    """The trajectories of a table with the tree's feature columns (then `extra`), for scoring with it.

    A column the tree never reads (`RewardTree.input_features`) may have missing values; a missing value
    in one it reads is a JetxError naming the column, the file and the tree.
    """
    reads = set(tree.input_features())
    for name in tree.feature_names:
        rows = _missing_rows(table, name) if name in reads and name in table.column_names else ()
        if len(rows):
            raise JetxError(f"{source} row {rows[0] + 1}, column '{name}': missing value, and the tree "
                            f"{tree_source} uses '{name}' ({len(rows)} of {table.num_rows} rows missing)")
    unread = [n for n in tree.feature_names if n not in reads]
    return trajectories_from_table(table, source, list(tree.feature_names) + list(extra), missing_ok=unread)
