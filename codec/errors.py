"""The one error hierarchy of mocodec.

Every error a caller can get from mocodec is a `MocodecError`, which is a `ValueError`, so
``except ValueError`` keeps working for code that does not know us. Messages say what is wrong,
where (file, line, clip, joint, frame) and, where there is one, what to do.

    MocodecError (ValueError)
    ├── InvalidParameterError   a bad argument: count < 2, a bound <= 0, an unknown method
    ├── InvalidClipError        arrays that do not make a clip: shapes, NaN, non-unit quaternions
    ├── ParseError              a mocap file that does not parse (carries path and line)
    ├── InputNotFoundError      also a FileNotFoundError: a missing file, or a folder given as one
    ├── OutputError             also an OSError: an output that cannot be written (a full disk, a
    │                           read-only folder, another process writing it); it is left as it was
    ├── StreamError             a stream that failed: the server said so, closed, or sent bad bytes
    └── FormatError             a container that is not a mocodec file, or not one we can read
        ├── UnsupportedVersionError   written by a newer mocodec (or a future format version)
        └── CorruptDataError          a checksum or length that does not match: never decoded
"""

from __future__ import annotations

__all__ = [
    "MocodecError",
    "InvalidParameterError",
    "InvalidClipError",
    "ParseError",
    "InputNotFoundError",
    "OutputError",
    "FormatError",
    "UnsupportedVersionError",
    "CorruptDataError",
    "StreamError",
]


class MocodecError(ValueError):
    """Base class of every mocodec error."""


class InvalidParameterError(MocodecError):
    """An argument outside its documented range."""


class InvalidClipError(MocodecError):
    """Arrays or a skeleton that do not form a valid clip."""


class ParseError(MocodecError):
    """A mocap file that does not parse.

    ``path`` and ``line`` (1-based, or None when the problem is not on one line) say where.
    """

    def __init__(self, message: str, path: str | None = None, line: int | None = None):
        self.path = None if path is None else str(path)
        self.line = line
        self.reason = message
        where = ""
        if self.path is not None:
            where = self.path + (f", line {line}" if line is not None else "") + ": "
        super().__init__(where + message)


class InputNotFoundError(MocodecError, FileNotFoundError):
    """A named input that does not exist or is not a regular file."""

    def __init__(self, message: str, path: str | None = None):
        self.path = None if path is None else str(path)
        ValueError.__init__(self, message)

    def __str__(self) -> str:  # FileNotFoundError would print errno-style text otherwise
        return ValueError.__str__(self)


class OutputError(MocodecError, OSError):
    """An output that cannot be written; ``path`` names it. The target keeps what it held."""

    def __init__(self, message: str, path: str | None = None):
        self.path = None if path is None else str(path)
        ValueError.__init__(self, message)

    def __str__(self) -> str:
        return ValueError.__str__(self)


class FormatError(MocodecError):
    """A container that is not a valid mocodec file."""


class UnsupportedVersionError(FormatError):
    """A mocodec file whose format version this decoder does not read."""


class CorruptDataError(FormatError):
    """Stored bytes whose checksum or length does not match: the data is never decoded."""


class StreamError(MocodecError):
    """A keyframe stream that failed: the server reported an error or closed the connection, or a
    message broke the protocol (docs/protocol.md). ``code``: the server's error code or the
    WebSocket close code, when there is one."""

    def __init__(self, message: str, code=None):
        self.code = code
        super().__init__(message)
