"""Reading chosen frames of an MP4 (OpenCV's FFmpeg), forward-only and cached per process.

Frames are decoded in order (seeking in long-GOP MP4s is not frame-exact), and the decoder of the last
video is kept open: a take's clips come in time order, so each decode continues where the last stopped.
"""

from __future__ import annotations

import numpy as np

_OPEN: dict = {}  # one open video per process: path -> [capture, next frame index]


def video_info(path: str) -> tuple[float, int, tuple[int, int]]:
    """``(fps, frame count, (width, height))`` of an MP4; ``FileNotFoundError`` naming it if it cannot be opened."""
    import cv2

    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise FileNotFoundError(f"{path}: cannot open video")
    try:
        fps = cap.get(cv2.CAP_PROP_FPS) or 30.0
        return float(fps), int(cap.get(cv2.CAP_PROP_FRAME_COUNT)), (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)),
                                                                     int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
    finally:
        cap.release()


def read_frames(path: str, idx: np.ndarray) -> np.ndarray:
    """(N, H, W, 3) uint8 RGB frames ``idx`` (increasing) of the video; ``ValueError`` if it ends before one."""
    import cv2

    path = str(path)
    want = [int(i) for i in idx]
    state = _OPEN.get(path)
    if state is None or state[1] > want[0]:
        for cap, _ in _OPEN.values():
            cap.release()
        _OPEN.clear()
        cap = cv2.VideoCapture(path)
        if not cap.isOpened():
            raise FileNotFoundError(f"{path}: cannot open video")
        state = _OPEN[path] = [cap, 0]
    cap = state[0]
    out, k = [], 0
    while k < len(want):
        ok, f = cap.read()
        if not ok:
            raise ValueError(f"{path}: the video ends at frame {state[1]}, before frame {want[k]}")
        if state[1] == want[k]:
            out.append(f[..., ::-1])
            k += 1
        state[1] += 1
    return np.stack(out)
