"""Which decoder a clip's metadata frame calls for: section 4's `decoder.ClipDecoder`, for a
tiered clip (SPEC 10) `tiers.TieredDecoder`, or for a lossless clip (SPEC 11)
`lossless_clip.LosslessDecoder`; all decode chunks, ranges and poses."""

from __future__ import annotations

from .decoder import EXPANSION, ClipDecoder
from .errors import FormatError
from .layout import decompress, meta_kind
from .lossless_clip import KIND, LosslessDecoder
from .tiers import KIND as TIERED, TieredDecoder

__all__ = ["open_decoder"]


def open_decoder(meta_frame: bytes, skeletons=None, dctx=None, what: str = "clip",
                 stored_bytes: int | None = None, skeleton_fields=None) -> ClipDecoder:
    """The decoder of the clip whose metadata frame this is (same arguments as `ClipDecoder`;
    ``stored_bytes`` bounds what a clip may decode to, SPEC 7.1). ``skeleton_fields``: where a
    lossless clip finds a shared skeleton's stored fields, when ``skeletons`` gives made
    `Skeleton`s (default: ``skeletons``)."""
    kind = meta_kind(decompress(meta_frame, f"{what} metadata", dctx))
    if kind == KIND:
        dec = LosslessDecoder(meta_frame, skeleton_fields or skeletons, dctx, what)
        if stored_bytes is not None and dec.frame_count * dec.skeleton.joint_count > EXPANSION * stored_bytes:
            raise FormatError(f"{what}: {dec.frame_count:,} frames of {dec.skeleton.joint_count} joints are more than the "
                              f"{stored_bytes:,} bytes the clip stores can hold ({EXPANSION:,} joint-frames a byte)")
        return dec
    if kind == TIERED:
        return TieredDecoder(meta_frame, skeletons, dctx, what, stored_bytes=stored_bytes)
    if kind is not None:
        raise FormatError(f"{what}: unknown clip kind {kind!r} (written by a newer mocodec?)")
    return ClipDecoder(meta_frame, skeletons, dctx, what, stored_bytes=stored_bytes)
