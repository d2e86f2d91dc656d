"""Opening a recorded sortie: ACMI text, Tacview's zipped ACMI, or a CSV / Parquet state log.

* ``.txt.acmi`` / ``.acmi``: ACMI 2.x text (jetx.sorties.acmi), UTF-8 (a byte order mark allowed). A file
  that starts with a zip signature is read as the zipped form whatever its name.
* ``.zip.acmi`` (Tacview's default): a zip archive holding one ACMI text member (``*.txt.acmi`` or
  ``*.acmi``). Its member is checked before it is read: at most `MAX_RECORDING_BYTES` uncompressed and
  at most `MAX_ZIP_RATIO` times its compressed size (a zip bomb is refused, not unpacked); the read
  itself stops at the limit whatever the archive claims.
* ``.csv`` / ``.parquet``: a state log, one row per sample of an object, columns

      time        s (non-decreasing per object)
      id          object id (text or integer)
      latitude    deg (WGS84)           longitude  deg            altitude  m above MSL
      roll        deg, right wing down positive;  pitch deg, nose up;  yaw  deg, true heading
      name, pilot, callsign   optional, what selectors match;  throttle  optional (0 idle, 1 mil, 2 max AB)

  An object exists from its first to its last row (one span, split at gaps like ACMI samples).

Every problem is one `JetxError` line naming the file (and line or row); nothing is half read.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from jetx.errors import JetxError
from jetx.limits import MAX_RECORDING_BYTES, MAX_ZIP_RATIO
from jetx.sorties.acmi import ObjectTrack, Recording, parse_text

LOG_COLUMNS = ("time", "id", "latitude", "longitude", "altitude", "roll", "pitch", "yaw")
_ZIP_MAGIC = b"PK\x03\x04"


def decode_utf8(data: bytes, source: str) -> str:
    """UTF-8 text (a leading byte order mark dropped); JetxError naming the line of the first bad byte."""
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise JetxError(f"{source} line {line}: not UTF-8 text (byte 0x{data[exc.start]:02x})") from None
    return text[1:] if text.startswith("\ufeff") else text


def _zip_member(path: Path) -> bytes:
    """The one ACMI member of a zipped recording, bounded in size and compression ratio."""
    try:
        with zipfile.ZipFile(path) as zf:
            members = [i for i in zf.infolist() if not i.is_dir()]
            acmi = [i for i in members if i.filename.lower().endswith(".acmi")] or members
            if len(acmi) != 1:
                names = ", ".join(i.filename for i in members[:5]) or "(none)"
                raise JetxError(f"{path}: a zipped recording holds one .txt.acmi file; this archive holds "
                                f"{len(members)} files ({names})")
            info = acmi[0]
            if info.file_size > MAX_RECORDING_BYTES:
                raise JetxError(f"{path}: {info.filename} is {info.file_size} bytes uncompressed, over the limit "
                                f"of {MAX_RECORDING_BYTES}")
            if info.file_size > MAX_ZIP_RATIO * max(info.compress_size, 1):
                raise JetxError(f"{path}: {info.filename} expands {info.file_size / max(info.compress_size, 1):.0f} "
                                f"times, over the limit of {MAX_ZIP_RATIO} (refusing a zip bomb)")
            with zf.open(info) as fh:
                data = fh.read(MAX_RECORDING_BYTES + 1)
            if len(data) > MAX_RECORDING_BYTES or len(data) > MAX_ZIP_RATIO * max(info.compress_size, 1):
                raise JetxError(f"{path}: {info.filename} unpacks to more than the archive states; refusing it")
            return data
    except (zipfile.BadZipFile, zipfile.LargeZipFile, NotImplementedError, RuntimeError) as exc:
        raise JetxError(f"{path}: unreadable zip archive ({' '.join(str(exc).split())[:100]})") from None


def read_recording(path: str | Path) -> Recording:
    """Read one recording (module docstring) into a `Recording`."""
    path = Path(path)
    if not path.is_file():
        raise JetxError(f"{path}: no such file")
    name = path.name.lower()
    if name.endswith((".csv", ".parquet", ".pq")):
        return read_state_log(path)
    size = path.stat().st_size
    with open(path, "rb") as fh:
        head = fh.read(4)
    if head == _ZIP_MAGIC:
        data = _zip_member(path)
    else:
        if not name.endswith(".acmi"):
            raise JetxError(f"{path}: not a recording jetx reads (.txt.acmi, .zip.acmi, .acmi, .csv or .parquet)")
        if size > MAX_RECORDING_BYTES:
            raise JetxError(f"{path}: {size} bytes, over the limit of {MAX_RECORDING_BYTES}")
        data = path.read_bytes()
    return parse_text(decode_utf8(data, str(path)), str(path))


def read_state_log(path: Path) -> Recording:
    """A CSV / Parquet state log (module docstring) as a `Recording` (absolute coordinates, no reference)."""
    from jetx.trainer.reward.tabular import read_table

    table = read_table(path)
    names = {n.lower(): n for n in table.column_names}
    missing = [c for c in LOG_COLUMNS if c not in names]
    if missing:
        raise JetxError(f"{path}: a state log needs columns {', '.join(LOG_COLUMNS)}; missing {', '.join(missing)}")
    if table.num_rows == 0:
        raise JetxError(f"{path}: no rows")
    cols = {c: table.column(names[c]).to_pylist() for c in names}
    rec = Recording(str(path), {"FileType": "state log", "FileVersion": ""}, {}, {})
    numeric = LOG_COLUMNS[2:] + ("time",)
    values = {}
    for c in numeric:
        try:
            arr = np.array([np.nan if v is None else float(v) for v in cols[c]], dtype=np.float64)
        except (TypeError, ValueError):
            bad = next(r for r, v in enumerate(cols[c], 1) if not _is_number(v))
            raise JetxError(f"{path} row {bad}, column '{names[c]}': {cols[c][bad - 1]!r} is not a number") from None
        bad_rows = np.flatnonzero(~np.isfinite(arr))
        if len(bad_rows):
            raise JetxError(f"{path} row {bad_rows[0] + 1}, column '{names[c]}': missing or not finite")
        values[c] = arr
    throttle = cols.get("throttle")
    for r in range(table.num_rows):
        oid = str(cols["id"][r]).strip()
        if not oid or oid == "None":
            raise JetxError(f"{path} row {r + 1}, column '{names['id']}': missing object id")
        obj = rec.objects.get(oid)
        if obj is None:
            obj = rec.objects[oid] = ObjectTrack(oid, alive=True, span_starts=[0])
        t = float(values["time"][r])
        if obj.times and t < obj.times[-1]:
            raise JetxError(f"{path} row {r + 1}: time goes backwards for object {oid} ({t:g} after {obj.times[-1]:g})")
        for key, col in (("Name", "name"), ("Pilot", "pilot"), ("CallSign", "callsign")):
            v = cols.get(col, [None] * table.num_rows)[r]
            if v not in (None, ""):
                obj.names.setdefault(key, set()).add(str(v))
        if throttle is not None and throttle[r] is not None:
            obj.throttle_times.append(t)
            obj.throttle_values.append(float(throttle[r]))
        obj.times.append(t)
        obj.transforms.append("|".join(repr(float(values[c][r])) for c in
                                       ("longitude", "latitude", "altitude", "roll", "pitch", "yaw")))
        obj.lines.append(r + 1)
    rec.end_time = float(values["time"].max())
    return rec


def _is_number(v: object) -> bool:
    try:
        float(v)  # type: ignore[arg-type]
        return True
    except (TypeError, ValueError):
        return False
