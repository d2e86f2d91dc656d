"""A streaming reader of Tacview ACMI 2.x text, as exporters (DCS World, Falcon BMS, X-Plane, recorders) write it.

The format (Tacview's "ACMI flight recordings 2.2" reference; 2.0 and 2.1 read the same way):

* Header: the first two lines are ``FileType=text/acmi/tacview`` and ``FileVersion=2.x``; a UTF-8 byte
  order mark before them is allowed. Windows line ends are allowed.
* ``#SECONDS`` starts a time frame, seconds after ``ReferenceTime``; frames may come at any, irregular,
  times but never go backwards (an error naming the line).
* ``ID,Key=Value,Key=Value...``: properties of object ``ID`` (hexadecimal); ``0`` is the global object
  (``ReferenceLongitude``, ``ReferenceLatitude``, ``ReferenceTime``, events). Commas and backslashes in a
  value are escaped with a backslash; a line ending in a backslash continues on the next one (a value with
  a line break, e.g. a briefing).
* ``T=`` is the object's transform, ``|``-separated, in one of four shapes: 3 fields ``Lon|Lat|Alt``,
  5 ``Lon|Lat|Alt|U|V``, 6 ``Lon|Lat|Alt|Roll|Pitch|Yaw`` or 9 ``Lon|Lat|Alt|Roll|Pitch|Yaw|U|V|Heading``.
  Longitude and latitude are degrees *offsets* from ``ReferenceLongitude`` / ``ReferenceLatitude``,
  altitude metres above mean sea level, angles degrees (roll positive right wing down, pitch nose up,
  yaw true heading). An empty field keeps the object's previous value (exporters delta-encode).
* ``-ID`` removes an object (destroyed or out of range); the same id may appear again later as a new
  existence span. ``//`` starts a comment line.

Only what the import needs is kept: per object its identifying properties (``Name``, ``Pilot``,
``CallSign``, ``Type``, ``Coalition``, ...: latest value, every value of the three a selector matches),
the raw ``T`` text of each sample with its time and line number (decoded later, and only for the
objects selected: parsing a 100 MB file stays a string split per line), ``Throttle`` samples, and the
times objects were removed. A malformed line is a `JetxError` "FILE line N: ..." and nothing is kept.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Callable, Iterable, Optional

import numpy as np

from jetx.errors import JetxError

HEADER_FILETYPE = "FileType=text/acmi/tacview"
SELECTOR_PROPERTIES = ("Name", "Pilot", "CallSign")
T_FIELDS = (3, 5, 6, 9)
# Where each T shape's fields go in (lon, lat, alt, roll, pitch, yaw); -1: not used (U, V, Heading).
_T_LAYOUT: dict[int, tuple[int, ...]] = {
    3: (0, 1, 2),
    5: (0, 1, 2, -1, -1),
    6: (0, 1, 2, 3, 4, 5),
    9: (0, 1, 2, 3, 4, 5, -1, -1, -1),
}


@dataclass
class ObjectTrack:
    """One object of a recording as read: properties, raw samples and existence spans.

    Attributes:
        id: the object id as written (hexadecimal text).
        props: latest value of every property other than T and Throttle.
        names: every value each of Name, Pilot and CallSign has taken (what selectors match).
        times, transforms, lines: per sample the frame time (s), the raw T text and its line number.
        throttle_times, throttle_values: the ``Throttle`` property's samples (s, as written).
        span_starts: index into `times` where each existence span starts (a removal ends a span).
        removed: span index -> time (s) the object was removed at.
    """

    id: str
    props: dict[str, str] = field(default_factory=dict)
    names: dict[str, set[str]] = field(default_factory=dict)
    times: list[float] = field(default_factory=list)
    transforms: list[str] = field(default_factory=list)
    lines: list[int] = field(default_factory=list)
    throttle_times: list[float] = field(default_factory=list)
    throttle_values: list[float] = field(default_factory=list)
    span_starts: list[int] = field(default_factory=list)
    removed: dict[int, float] = field(default_factory=dict)
    alive: bool = False

    def label(self) -> str:
        """How messages name the object: id and the identifying properties it has."""
        parts = [f"{k}={sorted(v)[0]!r}" for k, v in self.names.items() if v]
        return f"{self.id} ({', '.join(parts)})" if parts else self.id

    def drop_samples(self, before_index: int) -> None:
        """Forget samples [0, before_index) (the live client, once an episode is graded: bounded memory)."""
        if before_index <= 0:
            return
        del self.times[:before_index], self.transforms[:before_index], self.lines[:before_index]
        removed = {}
        starts = []
        for k, s in enumerate(self.span_starts):
            end = self.span_starts[k + 1] if k + 1 < len(self.span_starts) else None
            if end is not None and end <= before_index:
                continue  # the whole span is gone
            starts.append(max(0, s - before_index))
            if k in self.removed:
                removed[len(starts) - 1] = self.removed[k]
        self.span_starts, self.removed = starts, removed
        if self.alive and not starts and self.times:
            self.span_starts = [0]
        cut = self.times[0] if self.times else math.inf
        keep = [i for i, t in enumerate(self.throttle_times) if t >= cut - 60.0]
        self.throttle_times = [self.throttle_times[i] for i in keep]
        self.throttle_values = [self.throttle_values[i] for i in keep]


@dataclass
class Recording:
    """An ACMI recording as read: header, global properties and objects by id."""

    source: str
    header: dict[str, str]
    globals: dict[str, str]
    objects: dict[str, ObjectTrack]
    ref_lon: float = 0.0
    ref_lat: float = 0.0
    end_time: float = 0.0


_UNESCAPE = re.compile(r"\\(.)", re.S)


def _split_props(text: str) -> list[str]:
    """Split on commas not escaped with a backslash, then unescape (ACMI's escaping rule).

    Pieces of a plain split are joined back while the one before ends in an odd number of backslashes
    (its comma was escaped)."""
    out: list[str] = []
    for piece in text.split(","):
        if out and (len(out[-1]) - len(out[-1].rstrip("\\"))) % 2 == 1:
            out[-1] += "," + piece
        else:
            out.append(piece)
    return [_UNESCAPE.sub(r"\1", p) for p in out]


def _key_values(text: str, where: str) -> list[tuple[str, str]]:
    """(key, value) pairs of a property list. A piece without '=' after a property is taken as part of
    its value: a comma the writer did not escape (jetx's own titles, some hand-made files)."""
    out: list[tuple[str, str]] = []
    for prop in (_split_props(text) if "\\" in text else text.split(",")):
        key, sep, value = prop.partition("=")
        if not sep:
            if not out:
                raise JetxError(f"{where}: property {prop[:40]!r} has no '='")
            out[-1] = (out[-1][0], out[-1][1] + "," + prop)
            continue
        if not key:
            raise JetxError(f"{where}: a property with no name ({prop[:40]!r})")
        out.append((key, value))
    return out


def _float(text: str, where: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise JetxError(f"{where}: {what} {text.strip()[:40]!r} is not a number") from None
    if not math.isfinite(value):
        raise JetxError(f"{where}: {what} is {text.strip()} (not a finite number)")
    return value


class AcmiParser:
    """Incremental ACMI parser: feed lines (a file's, or a live stream's as they arrive), read `recording`.

    Args:
        source: the file (or stream) name used in messages.
        keep: which objects' samples to store (default all); the live client keeps only the jets it
            grades, so memory stays bounded however many objects the stream carries.
    """

    def __init__(self, source: str, keep: Optional[Callable[[ObjectTrack], bool]] = None) -> None:
        self.recording = Recording(source, {}, {}, {})
        self._keep = keep
        self._lineno = 0
        self._time = 0.0
        self._pending: Optional[str] = None
        self._pending_line = 0
        self._kept: dict[str, bool] = {}

    @property
    def lineno(self) -> int:
        """Lines read so far."""
        return self._lineno

    @property
    def time(self) -> float:
        """The current frame time, s."""
        return self._time

    def feed(self, lines: Iterable[str]) -> list[str]:
        """Parse complete lines (without their line ends); returns the ids removed by these lines."""
        rec = self.recording
        objects = rec.objects
        source = rec.source
        removed_ids: list[str] = []
        lineno = self._lineno
        for line in lines:
            lineno += 1
            if self._pending is not None:  # a backslash-continued line: the value holds a line break
                line = self._pending + "\n" + line
                start = self._pending_line
                self._pending = None
            else:
                start = lineno
            if line.endswith("\\") and (len(line) - len(line.rstrip("\\"))) % 2 == 1:
                self._pending, self._pending_line = line[:-1], start
                continue
            if len(rec.header) < 2:
                self._header_line(line, start)
                continue
            if not line:
                continue
            c = line[0]
            if c == "#":
                t = _float(line[1:], f"{source} line {start}", "frame time")
                if t < self._time:
                    raise JetxError(f"{source} line {start}: time goes backwards (#{line[1:].strip()} after "
                                    f"#{self._time:g})")
                self._time = t
                continue
            if c == "-":
                oid = line[1:].strip()
                obj = objects.get(oid)
                if obj is not None and obj.alive:
                    obj.alive = False
                    obj.removed[len(obj.span_starts) - 1] = self._time
                    removed_ids.append(oid)
                continue
            if c == "/" and line.startswith("//"):
                continue
            oid, sep, rest = line.partition(",")
            if not sep:
                raise JetxError(f"{source} line {start}: not an ACMI line (expected ID,Property=Value, #TIME, "
                                f"-ID or //comment): {line[:40]!r}")
            if oid == "0":
                self._global(rest, start)
                continue
            obj = objects.get(oid)
            if obj is None:
                obj = self._new_object(oid, start)
            if rest.startswith("T="):
                i = rest.find(",")
                tstr = rest[2:] if i < 0 else rest[2:i]
                props = None if i < 0 else rest[i + 1:]
            else:
                tstr, props = None, rest
            if props:
                self._props(obj, props, start)
            if tstr is not None:
                if not obj.alive:
                    obj.alive = True
                    obj.span_starts.append(len(obj.times))
                keep = self._kept.get(oid)
                if keep is None and self._keep is not None:
                    keep = self._kept[oid] = bool(self._keep(obj))
                if keep is not False:
                    obj.times.append(self._time)
                    obj.transforms.append(tstr)
                    obj.lines.append(start)
        self._lineno = lineno
        rec.end_time = self._time
        return removed_ids

    def reconsider(self, oid: str) -> None:
        """Ask `keep` again about an object (its identifying properties changed)."""
        self._kept.pop(oid, None)

    def _header_line(self, line: str, lineno: int) -> None:
        rec = self.recording
        text = line.lstrip("\ufeff").strip() if lineno == 1 else line.strip()
        if not text and lineno > 1:
            return
        if not rec.header:
            if text != HEADER_FILETYPE:
                raise JetxError(f"{rec.source} line {lineno}: not an ACMI recording (the first line must be "
                                f"{HEADER_FILETYPE}, got {text[:40]!r})")
            rec.header["FileType"] = text.partition("=")[2]
            return
        key, _, value = text.partition("=")
        if key != "FileVersion" or not value.startswith("2."):
            raise JetxError(f"{rec.source} line {lineno}: the second line must be FileVersion=2.x (ACMI 2.0-2.2), "
                            f"got {text[:40]!r}")
        rec.header["FileVersion"] = value

    def _new_object(self, oid: str, lineno: int) -> ObjectTrack:
        try:
            int(oid, 16)
        except ValueError:
            raise JetxError(f"{self.recording.source} line {lineno}: object id {oid[:20]!r} is not hexadecimal") from None
        obj = self.recording.objects[oid] = ObjectTrack(oid)
        return obj

    def _global(self, rest: str, lineno: int) -> None:
        rec = self.recording
        for key, value in _key_values(rest, f"{rec.source} line {lineno}"):
            if key == "Event":
                continue
            if key == "ReferenceLongitude":
                rec.ref_lon = _float(value, f"{rec.source} line {lineno}", "ReferenceLongitude")
            elif key == "ReferenceLatitude":
                rec.ref_lat = _float(value, f"{rec.source} line {lineno}", "ReferenceLatitude")
            rec.globals[key] = value

    def _props(self, obj: ObjectTrack, text: str, lineno: int) -> None:
        for key, value in _key_values(text, f"{self.recording.source} line {lineno}"):
            if key == "T":
                raise JetxError(f"{self.recording.source} line {lineno}: T= must be the first property")
            if key == "Throttle":
                if value:
                    obj.throttle_times.append(self._time)
                    obj.throttle_values.append(_float(value, f"{self.recording.source} line {lineno}", "Throttle"))
                continue
            obj.props[key] = value
            if key in SELECTOR_PROPERTIES and value:
                seen = obj.names.setdefault(key, set())
                if value not in seen:
                    seen.add(value)
                    self._kept.pop(obj.id, None)


def parse_text(text: str, source: str) -> Recording:
    """Parse a whole ACMI text (see the module docstring); JetxError "SOURCE line N: ..." if malformed."""
    if "\r" in text:
        text = text.replace("\r\n", "\n")
    parser = AcmiParser(source)
    parser.feed(text.split("\n"))
    if len(parser.recording.header) < 2:
        raise JetxError(f"{source}: not an ACMI recording (no FileType=text/acmi/tacview / FileVersion=2.x header)")
    if parser._pending is not None:
        raise JetxError(f"{source} line {parser._pending_line}: the line continues (ends in a backslash) past the "
                        "end of the file")
    return parser.recording


@dataclass
class Samples:
    """One existence span of an object, decoded: times and absolute geodetic poses.

    Attributes:
        times: [n] s, non-decreasing.
        lla: [n, 3] latitude deg, longitude deg, altitude m (MSL).
        rpy: [n, 3] roll, pitch, yaw deg; NaN where the recording gave no attitude (3- and 5-field T).
        removed_at: the time the object was removed (None: present until the recording ends).
    """

    times: np.ndarray
    lla: np.ndarray
    rpy: np.ndarray
    removed_at: Optional[float]


def decode_spans(rec: Recording, obj: ObjectTrack) -> list[Samples]:
    """Decode an object's raw T samples into one `Samples` per existence span (delta encoding resolved)."""
    spans: list[Samples] = []
    n = len(obj.times)
    for k, start in enumerate(obj.span_starts):
        stop = obj.span_starts[k + 1] if k + 1 < len(obj.span_starts) else n
        if stop <= start:
            continue
        vals = np.empty((stop - start, 6))
        last = [math.nan] * 6
        for row, i in enumerate(range(start, stop)):
            parts = obj.transforms[i].split("|")
            layout = _T_LAYOUT.get(len(parts))
            if layout is None:
                raise JetxError(f"{rec.source} line {obj.lines[i]}: T= has {len(parts)} fields (ACMI writes 3, 5, 6 "
                                "or 9: Lon|Lat|Alt[|Roll|Pitch|Yaw][|U|V[|Heading]])")
            for slot, text in zip(layout, parts):
                if slot >= 0 and text:
                    try:
                        v = float(text)
                    except ValueError:
                        raise JetxError(f"{rec.source} line {obj.lines[i]}: T= field {text[:20]!r} is not a "
                                        "number") from None
                    if v != v or v in (math.inf, -math.inf):
                        raise JetxError(f"{rec.source} line {obj.lines[i]}: T= field {text} is not finite")
                    last[slot] = v
            vals[row] = last
        if np.isnan(vals[:, :3]).any():
            row = int(np.flatnonzero(np.isnan(vals[:, :3]).any(axis=1))[0])
            raise JetxError(f"{rec.source} line {obj.lines[start + row]}: object {obj.id} has no position yet "
                            "(an empty T= field with no earlier value)")
        lla = np.column_stack([vals[:, 1] + rec.ref_lat, vals[:, 0] + rec.ref_lon, vals[:, 2]])
        bad = np.flatnonzero((np.abs(lla[:, 0]) > 90.0) | (np.abs(lla[:, 1]) > 540.0))
        if len(bad):
            raise JetxError(f"{rec.source} line {obj.lines[start + int(bad[0])]}: latitude {lla[bad[0], 0]:g} / "
                            f"longitude {lla[bad[0], 1]:g} is off the Earth")
        lla[:, 1] = (lla[:, 1] + 180.0) % 360.0 - 180.0
        spans.append(Samples(np.asarray(obj.times[start:stop], dtype=np.float64), lla, vals[:, 3:6],
                             obj.removed.get(k)))
    return spans


def throttle_at(obj: ObjectTrack, times: np.ndarray) -> Optional[np.ndarray]:
    """The ``Throttle`` property's value in force at each time (the last written at or before), or None if
    the object never had one; NaN before its first value."""
    if not obj.throttle_times:
        return None
    tt = np.asarray(obj.throttle_times)
    tv = np.asarray(obj.throttle_values)
    idx = np.searchsorted(tt, times, side="right") - 1
    out = np.where(idx >= 0, tv[np.clip(idx, 0, None)], np.nan)
    return out
