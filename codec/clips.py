"""Which decoder a clip's metadata frame calls for: section 4's `decoder.ClipDecoder`, or for a
lossless clip (SPEC 10) `lossless_clip.LosslessDecoder`; both decode chunks, ranges and poses."""

from __future__ import annotations

from .decoder import ClipDecoder
from .errors import FormatError
from .layout import decompress
from .lossless_clip import KIND, LosslessDecoder, meta_kind

__all__ = ["open_decoder"]


def open_decoder(meta_frame: bytes, skeletons=None, dctx=None, what: str = "clip") -> ClipDecoder:
    """The decoder of the clip whose metadata frame this is (same arguments as `ClipDecoder`)."""
    kind = meta_kind(decompress(meta_frame, f"{what} metadata", dctx))
    if kind == KIND:
        return LosslessDecoder(meta_frame, skeletons, dctx, what)
    if kind is not None:
        raise FormatError(f"{what}: unknown clip kind {kind!r} (written by a newer mocodec?)")
    return ClipDecoder(meta_frame, skeletons, dctx, what)
