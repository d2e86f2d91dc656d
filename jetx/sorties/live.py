"""Grading a live Tacview real-time telemetry stream (`jetx grade --live HOST:PORT`).

The protocol (Tacview's "Real-time Telemetry" reference): the simulator's exporter is the TCP host, jetx
the client. The host sends its handshake, ``XtraLib.Stream.0\\n Tacview.RealTimeTelemetry.0\\n HOSTNAME\\n``
and a NUL byte; the client answers ``XtraLib.Stream.0\\n Tacview.RealTimeTelemetry.0\\n CLIENTNAME\\n
PASSWORDHASH`` and a NUL, the hash being the CRC-32 (zlib's) of the password's UTF-16LE bytes in
lower-case hexadecimal ("0" without a password). The host then streams plain ACMI 2.x text, header first,
for as long as the session lasts.

`LiveGrader` feeds the stream, as it arrives, through the same ACMI parser and episode code as `jetx
import` (samples are stored only for the jets being graded, so memory stays bounded by one episode's
samples however busy the stream). An episode is graded the moment it ends: when the ego or the reference
is removed (``-ID``), or when the stream closes; with the same data the return is the one `jetx score`
gives for the recording imported, because it is computed by the same functions from the same samples.
A live episode longer than `MAX_LIVE_EPISODE_S` is graded there and a new one begins (a file imported
whole would hold it as one). `grade_live` reconnects after a dropped stream, `retries` times in a row at
most, and returns when the host is gone.
"""

from __future__ import annotations

import codecs
import socket
import time
import zlib
from typing import Any, Callable, Optional

from jetx.errors import JetxError
from jetx.limits import MAX_LIVE_EPISODE_S, MAX_LIVE_LINE_BYTES
from jetx.sorties.acmi import AcmiParser, ObjectTrack
from jetx.sorties.episodes import Reference, Runway, matches, select, sorties_of
from jetx.sorties.estimate import WINDOW_S
from jetx.sorties.grading import Grade, grade, tree_columns
from jetx.trainer.flight.task_names import check_task

PROTOCOL = ("XtraLib.Stream.0", "Tacview.RealTimeTelemetry.0")
CLIENT_NAME = "jetx"
_KEEP_S = 10.0  # samples kept before an episode boundary: covers every estimation window


def password_hash(password: str) -> str:
    """The handshake's password hash: CRC-32 of the UTF-16LE password, lower-case hex ('0' for none)."""
    return format(zlib.crc32(password.encode("utf-16-le")), "x") if password else "0"


def parse_address(text: str) -> tuple[str, int]:
    """HOST:PORT -> (host, port); JetxError for anything else."""
    host, sep, port = str(text).rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise JetxError(f"--live {text!r}: expected HOST:PORT (port 1-65535), e.g. 127.0.0.1:42674")
    return host.strip("[]"), int(port)


class LiveGrader:
    """Grades episodes from ACMI text fed in arbitrary chunks (module docstring)."""

    def __init__(self, tree: Any, task: str, ego: str, reference: Reference, source: str = "live stream",
                 window_s: float = WINDOW_S, max_steps: Optional[int] = None) -> None:
        tree_columns(tree)
        self.tree, self.task = tree, check_task(task)
        self.ego, self.reference = ego, reference
        self.source, self.window_s, self.max_steps = source, window_s, max_steps
        self.episodes = 0
        self._reset()

    def _reset(self) -> None:
        self.parser = AcmiParser(self.source, keep=self._keep)
        self._decoder = codecs.getincrementaldecoder("utf-8")()
        self._partial = ""
        self._graded: set[tuple[str, str, float]] = set()
        self._started = False

    def _keep(self, obj: ObjectTrack) -> bool:
        return matches(obj, self.ego) or (not isinstance(self.reference, Runway) and matches(obj, self.reference))

    def feed(self, data: bytes) -> list[Grade]:
        """Feed stream bytes; returns the episodes that ended in them."""
        try:
            text = self._decoder.decode(data)
        except UnicodeDecodeError:
            raise JetxError(f"{self.source} line {self.parser.lineno + 1}: not UTF-8 text") from None
        if not self._started:
            text = text.lstrip("\ufeff")
            self._started = bool(text)
        text = self._partial + text
        lines = text.split("\n")
        self._partial = lines.pop()
        if len(self._partial) > MAX_LIVE_LINE_BYTES:
            raise JetxError(f"{self.source} line {self.parser.lineno + 1}: a line longer than {MAX_LIVE_LINE_BYTES} "
                            "bytes; not an ACMI stream")
        out: list[Grade] = []
        for line in lines:
            removed = self.parser.feed([line[:-1] if line.endswith("\r") else line])
            if removed and any(self._role(oid) for oid in removed):
                out += self._grade_ended()
        out += self._grade_long()
        return out

    def close(self) -> list[Grade]:
        """The stream ended: grade what is left, and get ready for a new connection (the host sends the
        header and every object again). An unfinished last line is a stream cut mid-line: dropped."""
        out = self._grade_ended() if len(self.parser.recording.header) == 2 else []
        self._reset()
        return out

    def _role(self, oid: str) -> bool:
        obj = self.parser.recording.objects.get(oid)
        return obj is not None and self._keep(obj)

    def _chosen(self) -> tuple[list[ObjectTrack], list[Optional[ObjectTrack]]]:
        objects = [o for o in self.parser.recording.objects.values() if o.times]
        egos = [o for o in objects if matches(o, self.ego)]
        if isinstance(self.reference, Runway):
            return (select(objects, self.ego, "ego", self.source) if egos else []), [None]
        refs = [o for o in objects if matches(o, self.reference)]
        if not egos or not refs:
            return [], []
        return (select(objects, self.ego, "ego", self.source),
                select(objects, self.reference, "reference", self.source))

    def _grade_ended(self) -> list[Grade]:
        """Grade every episode not graded yet, then forget the samples no later episode needs."""
        egos, refs = self._chosen()
        rec = self.parser.recording
        found = []
        for ego in egos:
            for ref in refs:
                for s in sorties_of(rec, self.task, ego, ref, self.reference, self.window_s, self.max_steps):
                    key = (ego.id, "" if ref is None else ref.id, round(s.start_s, 6))
                    if key not in self._graded:
                        self._graded.add(key)
                        found.append(s)
        out = []
        for s in sorted(found, key=lambda s: s.start_s):
            out.append(grade(self.tree, s, self.episodes))
            self.episodes += 1
        for obj in [*egos, *refs]:
            if obj is None:
                continue
            if not obj.alive:
                obj.drop_samples(len(obj.times))
            else:
                obj.drop_samples(sum(1 for t in obj.times if t < self.parser.time - _KEEP_S))
        return out

    def _grade_long(self) -> list[Grade]:
        egos, _ = self._chosen()
        if any(e.times[-1] - e.times[0] > MAX_LIVE_EPISODE_S for e in egos if e.times):
            return self._grade_ended()
        return []


def _handshake(sock: socket.socket, password: str) -> bytes:
    """Read the host's handshake, answer it; returns stream bytes that came after it."""
    buf = b""
    while b"\0" not in buf:
        chunk = sock.recv(4096)
        if not chunk:
            raise ConnectionError("the host closed the connection during the handshake")
        buf += chunk
        if len(buf) > 65536:
            raise JetxError("the host's handshake is over 64 KiB: not a Tacview real-time telemetry host")
    head, _, rest = buf.partition(b"\0")
    lines = head.decode("utf-8", "replace").split("\n")
    if tuple(lines[:2]) != PROTOCOL:
        raise JetxError(f"the host is not a Tacview real-time telemetry host (its handshake starts "
                        f"{' / '.join(lines[:2])[:60]!r})")
    sock.sendall(f"{PROTOCOL[0]}\n{PROTOCOL[1]}\n{CLIENT_NAME}\n{password_hash(password)}\0".encode("utf-8"))
    return rest


def grade_live(address: str, grader: LiveGrader, password: str = "", retries: int = 3, retry_delay_s: float = 2.0,
               timeout_s: float = 60.0, on_grade: Optional[Callable[[Grade], None]] = None) -> list[Grade]:
    """Connect to a telemetry host and grade its stream until it is gone (module docstring).

    `on_grade` is called with each episode as it is graded; all of them are returned at the end. A
    stream silent for `timeout_s` counts as dropped. Returns after `retries` failed connections in a row.
    """
    host, port = parse_address(address)
    grades: list[Grade] = []

    def emit(found: list[Grade]) -> None:
        for g in found:
            grades.append(g)
            if on_grade is not None:
                on_grade(g)

    failures = 0
    while failures <= retries:
        try:
            sock = socket.create_connection((host, port), timeout=timeout_s)
        except OSError:
            failures += 1
            if failures <= retries:
                time.sleep(retry_delay_s)
            continue
        try:
            with sock:
                rest = _handshake(sock, password)
                failures = 0
                emit(grader.feed(rest))
                while True:
                    data = sock.recv(65536)
                    if not data:
                        break
                    emit(grader.feed(data))
        except (OSError, ConnectionError):
            failures += 1
        finally:
            emit(grader.close())
        if failures <= retries:
            time.sleep(retry_delay_s)
    return grades
