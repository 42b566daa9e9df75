"""``egotraj viz DATASET --key K --out PNG``: the trajectory as 3D boxes projected on the first frame."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from egotraj_data.geometry import intrinsics_matrix, project, rotvec_to_matrix

EDGES = [(0, 1), (0, 2), (0, 3), (1, 6), (1, 7), (2, 5), (2, 7), (3, 5), (3, 6), (4, 5), (4, 6), (4, 7)]


def boxes_over_time(rec: dict) -> np.ndarray:
    """(T, 8, 3) box corners: the initial box moved by each step's rigid motion (first-camera coordinates)."""
    R = rotvec_to_matrix(rec["rotvecs"].astype(float))
    c0 = rec["positions"][0].astype(float)
    corners = rec["init_bbox"].astype(float) - c0
    return np.einsum("tij,nj->tni", R, corners) + rec["positions"][:, None].astype(float)


def draw(rec: dict, out: str | Path, every: int = 3) -> Path:
    import cv2

    img = np.ascontiguousarray(rec["image"][..., ::-1]).copy()
    K = intrinsics_matrix(rec["fx"], rec["fy"], rec["cx"], rec["cy"])
    boxes = boxes_over_time(rec)
    T = len(boxes)
    for t in list(range(0, T, every)) + [T - 1]:
        uv = project(boxes[t], K)
        if not np.isfinite(uv).all():
            continue
        a = t / max(1, T - 1)
        colour = (int(255 * (1 - a)), 80, int(255 * a))  # blue -> red over time (BGR)
        for i, j in EDGES:
            cv2.line(img, tuple(np.round(uv[i]).astype(int)), tuple(np.round(uv[j]).astype(int)), colour, 1,
                     cv2.LINE_AA)
    path = cv2.imwrite(str(out), img)
    if not path:
        raise OSError(f"{out}: cannot write image")
    return Path(out)
