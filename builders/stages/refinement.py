"""Stage 4's refinement of one step: colored ICP of the first frame's object cloud onto frame t's depth.

The targets are frame t's points in a window around where a start motion puts the object, carried into
first-frame camera coordinates (OpenCV axes, metres) by the camera pose; the refinement itself is
:func:`~egotraj_builders.stages.rotation.refine_against_first`. :class:`~egotraj_builders.stages.motion.TrackedMotion`
runs it from one or two starts per step.
"""

from __future__ import annotations

import numpy as np
from egotraj_builders.stages.clouds import within
from egotraj_builders.stages.rotation import refine_against_first
from egotraj_builders.stages.track import median_depth

from egotraj_data.geometry import backproject_depth, project, transform_points


def target_window(points: np.ndarray, K: np.ndarray, pose_t: np.ndarray, size: tuple[int, int],
                  margin_px: int) -> tuple[slice, slice] | None:
    """The image window (rows, columns) of frame t that holds ``points`` (first-frame coordinates), with a margin.

    ``pose_t``: frame t's camera (``T_first_from_t``); ``size``: (H, W). None where fewer than 3 points project.
    """
    uv = project(transform_points(np.linalg.inv(pose_t), points), K)  # NaN behind the camera
    uv = uv[np.isfinite(uv).all(1)]
    if len(uv) < 3:
        return None
    (H, W), m = size, margin_px
    cols = slice(int(max(0, uv[:, 0].min() - m)), int(min(W, uv[:, 0].max() + m + 1)))
    rows = slice(int(max(0, uv[:, 1].min() - m)), int(min(H, uv[:, 1].max() + m + 1)))
    return rows, cols


def refine_step(source, init: np.ndarray, K: np.ndarray, rgb_t: np.ndarray, depth_t: np.ndarray,
                pose_t: np.ndarray, dynamic_t: np.ndarray | None = None, *, max_dist: float, lambda_geometric: float,
                margin_px: int, depth_window: int = 1) -> tuple[np.ndarray, float, float, np.ndarray]:
    """The first frame's object cloud ``source`` (Open3D) refined onto frame t from the start motion ``init``.

    Frame t: ``rgb_t`` (H, W, 3) uint8, ``depth_t`` (H, W) metres, camera ``pose_t``, ``dynamic_t`` (H, W) other
    moving pixels (hands) left out, if known. The targets are the frame's points in the window around the
    predicted object (``margin_px``; a ``depth_window`` x ``depth_window`` NaN-aware median of depth where > 1)
    within twice ``max_dist`` (metres) of it. Returns the refined motion, its fitness and inlier RMSE, and the
    target points (first-frame coordinates); the start, fitness 0 and NaN where the object is out of sight.
    """
    pred = transform_points(init, np.asarray(source.points))
    win = target_window(pred, K, pose_t, depth_t.shape, margin_px)
    if win is None:
        return init, 0.0, float("nan"), np.zeros((0, 3))
    full = np.full(depth_t.shape, np.nan, dtype=np.float32)  # the window's depth, NaN elsewhere and on hands
    full[win] = depth_t[win] if depth_window <= 1 else median_depth(depth_t[win], depth_window)
    if dynamic_t is not None:
        full[dynamic_t] = np.nan
    pts, valid = backproject_depth(full, K)
    tgt = transform_points(pose_t, pts[valid])
    rgb = rgb_t[valid].astype(np.float64) / 255.0
    near = within(tgt, pred, 2.0 * max_dist)
    return *refine_against_first(source, tgt[near], rgb[near], init, max_dist=max_dist,
                                 lambda_geometric=lambda_geometric), tgt[near]
