"""Websocket frames from the browser (RFC 6455), read one whole message at a time, and the check that a
message is one the viser client sends.

The proxy relays what the backend sends untouched, but it reads what the browser sends: frame by frame,
reassembling fragmented messages, so that it can drop a malformed or unexpected message (with one log
line) before the viser backend tries to decode it. The frames of a message that passes are forwarded
byte for byte (still masked), so the backend sees exactly what the browser sent.
"""

from __future__ import annotations

import asyncio
import math
from dataclasses import dataclass
from typing import Any

MAX_MESSAGE_BYTES = 1 << 20  # browser -> server: GUI events and camera poses are a few hundred bytes
CONTINUATION, TEXT, BINARY, CLOSE, PING, PONG = 0x0, 0x1, 0x2, 0x8, 0x9, 0xA
# What the viser client sends in a page that uploads no files and shares no URL: camera poses, GUI
# input changes, button holds, clicks and pointer events on the scene, command-palette entries.
# ShareUrlRequest is not among them: it would make the server open a tunnel to an outside service.
CLIENT_MESSAGES = frozenset({
    "ViewerCameraMessage", "GuiUpdateMessage", "GuiButtonHoldMessage", "SceneNodeClickMessage",
    "ScenePointerMessage", "CommandTriggerMessage",
})
MAX_VALUE_ITEMS = 64
MAX_TEXT_CHARS = 10_000


class FrameError(Exception):
    """The browser broke the websocket protocol (the connection is closed)."""


@dataclass
class Message:
    """One message from the browser: its opcode, unmasked payload and the raw frames that carried it."""

    opcode: int
    payload: bytes
    raw: bytes


async def read_frame(reader: asyncio.StreamReader, max_bytes: int = MAX_MESSAGE_BYTES) -> tuple[bool, int, bytes, bytes]:
    """(fin, opcode, unmasked payload, raw bytes) of the next client frame; FrameError if it is invalid."""
    head = await reader.readexactly(2)
    fin, rsv, opcode = bool(head[0] & 0x80), head[0] & 0x70, head[0] & 0x0F
    masked, length = bool(head[1] & 0x80), head[1] & 0x7F
    raw = bytearray(head)
    if rsv:
        raise FrameError("reserved bits set (no extension was negotiated)")
    if not masked:
        raise FrameError("unmasked frame from the browser")
    if opcode not in (CONTINUATION, TEXT, BINARY, CLOSE, PING, PONG):
        raise FrameError(f"unknown opcode {opcode}")
    if length >= 126:
        ext = await reader.readexactly(2 if length == 126 else 8)
        raw += ext
        length = int.from_bytes(ext, "big")
    if opcode >= CLOSE and (length > 125 or not fin):
        raise FrameError("oversized or fragmented control frame")
    if length > max_bytes:
        raise FrameError(f"a frame of {length} bytes (at most {max_bytes})")
    key = await reader.readexactly(4)
    data = await reader.readexactly(length)
    raw += key
    raw += data
    payload = bytes(b ^ key[i % 4] for i, b in enumerate(data)) if length < 256 else _unmask(data, key)
    return fin, opcode, payload, bytes(raw)


def _unmask(data: bytes, key: bytes) -> bytes:
    import numpy as np

    n = len(data)
    mask = np.frombuffer((key * (n // 4 + 1))[:n], dtype=np.uint8)
    return (np.frombuffer(data, dtype=np.uint8) ^ mask).tobytes()


async def read_message(reader: asyncio.StreamReader, max_bytes: int = MAX_MESSAGE_BYTES) -> list[Message]:
    """The next data message (with any control frames that arrived between its fragments, first).

    Returns a list: control frames as their own messages, then the data message, reassembled.
    """
    out: list[Message] = []
    opcode, parts, raws, size = None, [], [], 0
    while True:
        fin, op, payload, raw = await read_frame(reader, max_bytes)
        if op >= CLOSE:
            out.append(Message(op, payload, raw))
            if opcode is None:
                return out
            continue
        if opcode is None:
            if op == CONTINUATION:
                raise FrameError("continuation frame without a message")
            opcode = op
        elif op != CONTINUATION:
            raise FrameError("new message inside a fragmented one")
        size += len(payload)
        if size > max_bytes:
            raise FrameError(f"a message of more than {max_bytes} bytes")
        parts.append(payload)
        raws.append(raw)
        if fin:
            out.append(Message(opcode, b"".join(parts), b"".join(raws)))
            return out


def _plain_value(value: Any, depth: int = 0) -> bool:
    if isinstance(value, bool) or value is None:
        return True
    if isinstance(value, int):
        return abs(value) < 2 ** 53
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, str):
        return len(value) <= MAX_TEXT_CHARS
    if isinstance(value, (list, tuple)) and depth == 0:
        return len(value) <= MAX_VALUE_ITEMS and all(_plain_value(v, 1) for v in value)
    return False


def message_problem(message: Message) -> str | None:
    """Why a browser message must be dropped, or None if it is one the viser client sends.

    A data message must be binary, decode as a viser message (viser's own decoder), be of a type the
    client sends (`CLIENT_MESSAGES`) and, for a GUI input change, change only ``value`` to a plain value
    (a finite number, bool, short string, or a short flat list of those).
    """
    if message.opcode == TEXT:
        return "a text message (viser speaks binary)"
    try:
        from viser.infra import Message as ViserMessage

        decoded = ViserMessage.deserialize(message.payload)
    except Exception as exc:  # any decoding failure means the same thing: not a viser message
        return f"not a viser message ({exc.__class__.__name__})"
    kind = type(decoded).__name__
    if kind not in CLIENT_MESSAGES:
        return f"a {kind}, which the viser client never sends"
    if kind == "GuiUpdateMessage":
        updates = getattr(decoded, "updates", None)
        if not isinstance(getattr(decoded, "uuid", None), str) or not isinstance(updates, dict) \
                or set(updates) != {"value"}:
            return "a GUI update of something other than an input's value"
        if not _plain_value(updates["value"]):
            return "a GUI update with a value that is not a plain number, bool, string or list"
    return None
