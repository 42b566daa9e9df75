"""Image encoding for everything the builders write (OpenCV): JPEG / PNG bytes, and depth as 16-bit PNG."""

from __future__ import annotations

import numpy as np

from egotraj_data.conventions import DEPTH_SCALE_MM
from egotraj_data.geometry import has_depth


def jpeg_bytes(rgb: np.ndarray, quality: int = 90) -> bytes:
    """(H, W, 3) uint8 RGB -> JPEG bytes."""
    import cv2

    ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(rgb[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return buf.tobytes()


def png_bytes(img: np.ndarray) -> bytes:
    """(H, W) single-channel (uint8 / uint16) or (H, W, 3) RGB -> PNG bytes."""
    import cv2

    ok, buf = cv2.imencode(".png", np.ascontiguousarray(img[..., ::-1]) if img.ndim == 3 else img)
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def depth_png_bytes(depth_m: np.ndarray) -> bytes:
    """Depth in metres (0, negative or non-finite = no measurement) -> 16-bit PNG of millimetres, 0 = none.

    Values are rounded to the millimetre; beyond 65.535 m they saturate.
    """
    d = np.asarray(depth_m, dtype=np.float64)
    mm = np.where(has_depth(d), np.round(d * DEPTH_SCALE_MM), 0)
    return png_bytes(np.clip(mm, 0, 65535).astype(np.uint16))
