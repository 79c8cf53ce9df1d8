"""Reading source files as text: existence checks and tolerant decoding, in one place."""

from __future__ import annotations

import os
from pathlib import Path

from ..codec.errors import InputNotFoundError, ParseError

__all__ = ["read_text", "check_input"]


def check_input(path) -> Path:
    """``path`` as a Path, or InputNotFoundError when it is missing or not a regular file."""
    p = Path(path)
    if not p.exists():
        raise InputNotFoundError(f"{p}: no such file", path=str(p))
    if p.is_dir():
        raise InputNotFoundError(f"{p}: is a folder, expected a file", path=str(p))
    if not os.access(p, os.R_OK):
        raise InputNotFoundError(f"{p}: not readable (check its permissions)", path=str(p))
    return p


def read_text(path) -> tuple[Path, str]:
    """The file's text. UTF-8 where valid, else latin-1 (HDM05 AMC headers hold latin-1 bytes)."""
    p = check_input(path)
    data = p.read_bytes()
    if not data.strip():
        raise ParseError("the file is empty", str(p))
    if b"\0" in data[:4096]:
        raise ParseError("the file is binary, not text", str(p))
    if data.startswith(b"\xef\xbb\xbf"):  # a UTF-8 byte-order mark, as some Windows tools write
        data = data[3:]
    try:
        return p, data.decode("utf-8")
    except UnicodeDecodeError:
        return p, data.decode("latin-1")
