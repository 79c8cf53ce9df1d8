"""Names stored in a file that a reader may turn into a path: clip names and shard file names.
Each is checked where it is read and made safe where it is written."""

from __future__ import annotations

import re

__all__ = ["clip_name", "is_safe_name", "is_shard_file"]

_UNSAFE = re.compile(r"[/\\.\s\x00-\x1f\x7f]+")
_SHARD_FILE = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,250}\.mch5")


def clip_name(name: str, taken: set) -> str:
    """A clip's stored name: ``name`` with path separators, dots, whitespace and control
    characters made ``_`` (a name read from a file never becomes a path), numbered ``_2``,
    ``_3``, ... past the names in ``taken``; the result is added to ``taken``."""
    base = _UNSAFE.sub("_", name).strip("_") or "clip"
    out, n = base, 2
    while out in taken:
        out, n = f"{base}_{n}", n + 1
    taken.add(out)
    return out


def is_safe_name(name) -> bool:
    """True for a clip name a reader may turn into a file name: a non-empty string with no path
    separator, no ``..``, no NUL or other control character (SPEC 9.1)."""
    return (isinstance(name, str) and bool(name) and "/" not in name and "\\" not in name and ".." not in name
            and not any(ord(c) < 0x20 or ord(c) == 0x7F for c in name))


def is_shard_file(name) -> bool:
    """True for a plain ``.mch5`` file name: letters, digits, ``_ . -``, no separator, no ``..``."""
    return isinstance(name, str) and bool(_SHARD_FILE.fullmatch(name)) and ".." not in name
