"""Deterministic file writers shared by the synthetic layouts.

Deterministic file writers shared by the synthetic layouts: JSON, MP4, tar members, RLE masks
(images are encoded by :mod:`egotraj_builders.images`).
"""

from __future__ import annotations

import io
import json
import os
import tarfile
from pathlib import Path

import numpy as np

JPEG_QUALITY = 95
VIDEO_CODECS = {"mp4v": "mp4v", "ffv1": "FFV1"}  # :class:`Mp4Writer`'s codecs -> OpenCV's four-character codes


def write_json(path: Path, obj) -> None:
    """Write JSON with sorted keys and a trailing newline, atomically (same input, same bytes)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=1, sort_keys=True) + "\n")
    os.replace(tmp, path)


def write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path``, creating its folder."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)


class Mp4Writer:
    """An MP4 through OpenCV's bundled FFmpeg, 30 fps by default: MPEG-4 Part 2 (``mp4v``) or lossless FFV1.

    ``mp4v``: measured on the synthetic texture, mean luma error about 2 grey levels; colour errs more, since
    the video is 4:2:0 like the real Ego-Exo4D MP4s. A key frame in every 12. Its motion compensation biases what
    the pixels say of parallax: on a diagnosis take at exact depth the photometric plane came out 1.2 % too far
    from this MP4, and 0.14 % too near from the same frames in FFV1 (``benchmarks/README.md``, stop 49).
    ``ffv1``: lossless, every frame exactly as rendered, to tell what the codec costs from what the methods do.
    """

    def __init__(self, path: Path, size: tuple[int, int], fps: float = 30.0, codec: str = "mp4v"):
        import cv2

        if codec not in VIDEO_CODECS:
            raise ValueError(f"{path}: video codec must be one of {tuple(VIDEO_CODECS)}, got {codec!r}")
        path.parent.mkdir(parents=True, exist_ok=True)
        self._w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*VIDEO_CODECS[codec]), fps, size)
        if not self._w.isOpened():
            raise RuntimeError(f"{path}: OpenCV cannot open a {codec} writer")

    def write(self, rgb: np.ndarray) -> None:
        """Append one (H, W, 3) uint8 RGB frame."""
        self._w.write(np.ascontiguousarray(rgb[..., ::-1]))

    def close(self) -> None:
        """Finish the file."""
        self._w.release()


class TarWriter:
    """A tar with fixed metadata (mtime 0, uid 0, mode 0644) so identical members give identical bytes."""

    def __init__(self, path: Path):
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._tmp = path.with_name(path.name + ".tmp")
        self._tar = tarfile.open(self._tmp, "w", format=tarfile.USTAR_FORMAT)

    def add(self, name: str, data: bytes) -> None:
        """Add a member ``name`` holding ``data``."""
        info = tarfile.TarInfo(name)
        info.size, info.mtime, info.mode = len(data), 0, 0o644
        info.uid = info.gid = 0
        info.uname = info.gname = ""
        self._tar.addfile(info, io.BytesIO(data))

    def close(self) -> None:
        """Finish the tar and move it into place."""
        self._tar.close()
        os.replace(self._tmp, self.path)


def rle_encode(mask: np.ndarray) -> list[int]:
    """HOT3D-Clips RLE (``clip_util``): row-major flatten, ``[start, length, ...]`` with 1-based starts."""
    flat = np.concatenate([[0], np.asarray(mask, bool).ravel().astype(np.int8), [0]])
    change = np.flatnonzero(np.diff(flat))
    starts, ends = change[0::2], change[1::2]
    out = np.empty(2 * len(starts), dtype=np.int64)
    out[0::2] = starts + 1
    out[1::2] = ends - starts
    return out.tolist()
