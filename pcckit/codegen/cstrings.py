"""The one way a string reaches generated C: as an escaped C string literal."""

from __future__ import annotations

_SAFE = frozenset("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789_.-+:,;()[]{}=<> ")


def c_string(text: str) -> str:
    """``text`` as a C99 string literal: every byte outside a small printable set becomes an octal
    escape, so the literal is also safe inside a C comment (no quote, backslash, newline, '*/',
    '?' trigraph or non-ASCII byte survives)."""
    out = []
    for b in str(text).encode("utf-8"):
        ch = chr(b)
        out.append(ch if ch in _SAFE else f"\\{b:03o}")
    return '"' + "".join(out) + '"'
