"""How jetx touches the file system: atomic outputs, safe file names, read-only SQLite opens.

* Every output file is written to a temporary file in its own folder and renamed into place
  (`atomic_output`, `write_text_atomic`, `write_bytes_atomic`), so a write that fails (disk full, a file
  size limit, a kill) leaves the previous file as it was and no half-written file behind.
* A name taken from data (an annotator, a feature, a run) becomes a file name only through
  `safe_filename`, and a path built from one is checked with `inside` before anything is written.
* `sqlite_readonly_uri` quotes a path for SQLite's `file:` URIs, so a folder named with `#`, `?` or `%`
  opens the right file read-only instead of a truncated path that SQLite would create.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import tempfile
from pathlib import Path
from typing import Iterator
from urllib.parse import quote

from jetx.errors import JetxError

MAX_FILENAME_CHARS = 80  # well below every file system's 255-byte limit, with room for a suffix
_UNSAFE = re.compile(r"[^A-Za-z0-9._-]")


def describe_os_error(path: str | Path, exc: OSError) -> str:
    """One line naming `path` and what the operating system said, for a JetxError."""
    reason = exc.strerror or exc.__class__.__name__
    return f"{os.fsdecode(path)!r}: {reason}"


def check_output_path(path: str | Path) -> Path:
    """`path` as an output file: refused (JetxError) if it is a folder or its folder does not exist."""
    out = Path(path)
    if out.is_dir():
        raise JetxError(f"{os.fsdecode(out)!r}: is a folder; give a file name to write")
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise JetxError(f"{os.fsdecode(parent)!r}: no such folder to write {out.name!r} in")
    return out


@contextlib.contextmanager
def atomic_output(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside `path`; on success it replaces `path` atomically.

    For writers that want a file name (pyarrow, plotly, graphviz). If the block raises, the temporary
    file is removed and `path` is untouched; an OSError becomes a one-line JetxError naming `path`.
    A new file gets the permissions the umask gives; an existing file keeps its own.
    """
    out = check_output_path(path)
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f".{out.name[:40]}.", suffix=".part", dir=out.parent or ".")
    except OSError as exc:
        raise JetxError(f"cannot write {describe_os_error(out, exc)}") from None
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        try:
            mode = os.stat(out).st_mode & 0o7777
        except OSError:
            umask = os.umask(0)
            os.umask(umask)
            mode = 0o666 & ~umask
        os.chmod(tmp, mode)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, out)
    except OSError as exc:
        raise JetxError(f"cannot write {describe_os_error(out, exc)}") from None
    finally:
        with contextlib.suppress(OSError):
            tmp.unlink()


def write_bytes_atomic(path: str | Path, data: bytes) -> Path:
    """Write `data` to `path` atomically (see `atomic_output`); returns the path."""
    with atomic_output(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_text_atomic(path: str | Path, text: str, encoding: str = "utf-8") -> Path:
    """Write `text` to `path` atomically (see `atomic_output`); returns the path."""
    return write_bytes_atomic(path, text.encode(encoding, "surrogateescape"))


def safe_filename(name: str, suffix: str = "") -> str:
    """A file name made from `name`: letters, digits, `.`, `_` and `-` only, no leading dot, at most
    `MAX_FILENAME_CHARS` characters before `suffix`.

    A name that had to change gets a short digest of the original appended, so two different names never
    map to the same file (`a/b` and `a_b` differ).
    """
    clean = _UNSAFE.sub("_", name).lstrip(".") or "_"
    if clean != name or len(clean) > MAX_FILENAME_CHARS:
        digest = hashlib.sha256(name.encode("utf-8", "surrogatepass")).hexdigest()[:8]
        clean = f"{clean[: MAX_FILENAME_CHARS - 9]}-{digest}"
    return clean + suffix


def inside(folder: str | Path, path: str | Path) -> Path:
    """`path` resolved, refused (JetxError) unless it lies inside `folder` (symbolic links followed)."""
    root = Path(folder).resolve()
    target = Path(path).resolve()
    if target != root and root not in target.parents:
        raise JetxError(f"{os.fsdecode(path)!r}: outside the output folder {os.fsdecode(root)!r}")
    return target


def sqlite_readonly_uri(path: str | Path) -> str:
    """An SQLite URI that opens exactly `path` read-only, whatever characters its name holds."""
    raw = os.fsencode(Path(path).absolute())
    return "file:" + quote(raw, safe="/") + "?mode=ro"
