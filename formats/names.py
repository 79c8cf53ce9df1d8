"""Names stored in a file that a reader may turn into a path or print: clip names and shard file
names. Each is checked where it is read (`name_problem`, `is_safe_name`) and made safe where it
is written (`clip_name`); a name from a file is printed through `shown`."""

from __future__ import annotations

import re
import unicodedata

__all__ = ["clip_name", "is_safe_name", "name_problem", "is_shard_file", "shown", "NAME_MAX_BYTES"]

# a clip name, UTF-8: with ".bvh" it is a file name on every file system
NAME_MAX_BYTES = 200
# Unicode categories that must not reach a file name or a terminal: controls (NUL, newline, the
# escape of terminal codes), format characters (a right-to-left override), surrogates, line and
# paragraph separators
_HIDDEN = ("Cc", "Cf", "Cs", "Zl", "Zp")
_UNSAFE = re.compile(r"[/\\.\s\x00-\x1f\x7f]+")
_SHARD_FILE = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,250}\.mch5")


def _hidden(text: str) -> bool:
    return not text.isprintable() and any(unicodedata.category(ch) in _HIDDEN for ch in text)


def clip_name(name: str, taken: set) -> str:
    """A clip's stored name: ``name`` with path separators, dots, whitespace and control or
    format characters made ``_`` (a name read from a file never becomes a path), cut to
    NAME_MAX_BYTES, numbered ``_2``, ``_3``, ... past the names in ``taken``; the result (which
    `name_problem` accepts) is added to ``taken``."""
    base = "".join("_" if unicodedata.category(ch) in _HIDDEN else ch for ch in str(name))
    base = _UNSAFE.sub("_", base).strip("_") or "clip"
    base = base.encode("utf-8", "ignore")[: NAME_MAX_BYTES - 8].decode("utf-8", "ignore") or "clip"  # room for "_N"
    out, n = base, 2
    while out in taken:
        out, n = f"{base}_{n}", n + 1
    taken.add(out)
    return out


def name_problem(name) -> str | None:
    """Why ``name`` cannot be a clip name (SPEC 2.1), or None: a name becomes a file name and is
    printed, so it is a non-empty string of at most NAME_MAX_BYTES bytes of UTF-8 with no path
    separator, no ``..`` and no control, format or separator character. A checksum does not
    vouch for a name: whoever wrote the file computed it."""
    if not isinstance(name, str):
        return "it is not a string"
    if not name:
        return "it is empty"
    if len(name.encode("utf-8", "surrogatepass")) > NAME_MAX_BYTES:
        return f"it is longer than {NAME_MAX_BYTES} bytes"
    if "/" in name or "\\" in name:
        return "it holds a path separator"
    if ".." in name or name == ".":
        return "it holds '..'" if ".." in name else "it names a folder"
    if _hidden(name):
        return "it holds a control character"
    return None


def is_safe_name(name) -> bool:
    """True for a clip name a reader may turn into a file name (`name_problem` finds nothing)."""
    return name_problem(name) is None


def is_shard_file(name) -> bool:
    """True for a plain ``.mch5`` file name: letters, digits, ``_ . -``, no separator, no ``..``."""
    return isinstance(name, str) and bool(_SHARD_FILE.fullmatch(name)) and ".." not in name


def shown(text, width: int = 80) -> str:
    """A name read from a file, safe to print: control characters escaped, cut to ``width``."""
    text = str(text)
    if not text.isprintable():
        text = text.encode("unicode_escape", "backslashreplace").decode("ascii")
    return text if len(text) <= width else text[: width - 3] + "..."
