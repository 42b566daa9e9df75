"""Stage 4's refinement of one step: colored ICP of the object's model onto frame t's depth.

The targets are frame t's points in a window around where a start motion puts the object, carried into
first-frame camera coordinates (OpenCV axes, metres) by the camera pose; the refinement itself is
:func:`~egotraj_builders.stages.rotation.refine_against_first`. :class:`~egotraj_builders.stages.motion.TrackedMotion`
runs it from one or two starts per step. The model is the first frame's object cloud, grown by the faces later
frames show (:class:`GrowingModel`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from egotraj_builders.stages.clouds import make_cloud, within
from egotraj_builders.stages.rotation import refine_against_first
from egotraj_builders.stages.track import median_depth

from egotraj_data.geometry import backproject_depth, geodesic_angle, pixel_index, project, transform_points


@dataclass
class GrowingModel:
    """The refinement's model of the object, in first-frame coordinates: the first frame's cloud, then grown.

    Once a refinement fits with ``min_fitness`` or more and its motion has turned ``turn_deg`` (degrees) from the
    motion of the last growth (the first frame's, at first), frame t's target points are carried back into
    first-frame coordinates by that motion. They are added, with their colours, where the first frame allows them
    to be the object: inside its mask (``mask0``), behind the surface it saw there (``depth0``, metres, less
    ``margin``) by no more than the object's size (the diagonal of its first-frame points' extent), and within
    ``reach`` (metres) of the model so far. The faces a turn brings into view were hidden behind that surface and
    join the faces already modelled. The table beside the object and a hand over it lie outside the mask, and
    what the carried-back view puts behind the object (the table behind a box turned 90°) is out of reach. A box
    turned 100° (tuning raw take 0, exact depth) drifted to 20° off when fitted to frame 0's faces alone; with
    the faces it turned into view, 2.1°. ``cloud``: the model as an Open3D cloud (``voxel``, normals within
    ``normal_radius``, metres); ``K``: the pinhole intrinsics.
    """

    points: np.ndarray
    colors: np.ndarray
    cloud: object
    voxel: float
    normal_radius: float
    mask0: np.ndarray
    depth0: np.ndarray
    K: np.ndarray
    turn_deg: float = 30.0
    margin: float = 0.005
    reach: float = 0.01
    min_fitness: float = 0.9
    reference: np.ndarray = field(init=False)  # the motion at the last growth
    size: float = field(init=False)  # metres, the first frame's points' extent (diagonal)

    @classmethod
    def of(cls, source, mask0: np.ndarray, depth0: np.ndarray, K: np.ndarray, voxel: float, normal_radius: float,
           turn_deg: float | None) -> GrowingModel | None:
        """The model of the first frame's object cloud ``source`` (Open3D); None without one or ``turn_deg``."""
        if source is None or not turn_deg:
            return None
        return cls(np.asarray(source.points), np.asarray(source.colors), source, voxel, normal_radius, mask0, depth0,
                   K, turn_deg)

    def __post_init__(self):
        """The reference motion (the first frame's) and the object's size (metres) from the first frame's points."""
        self.reference = np.eye(4)
        self.size = float(np.linalg.norm(np.ptp(self.points, axis=0)))

    def allowed(self, P: np.ndarray) -> np.ndarray:
        """(N,) bool: which of ``P`` (N, 3; first-frame coordinates) the first frame allows to be the object."""
        u, v, ok = pixel_index(project(P, self.K), self.mask0.shape)  # never inside behind the camera
        ui, vi = u[ok], v[ok]
        z0 = self.depth0[vi, ui]
        z0 = np.where(np.isfinite(z0), z0, P[ok, 2])  # no depth there: only the mask says
        out = np.zeros(len(P), bool)
        out[ok] = self.mask0[vi, ui] & (P[ok, 2] >= z0 - self.margin) & (P[ok, 2] <= z0 + self.size)
        return out & within(P, self.points, self.reach)

    def grow(self, M: np.ndarray, fitness: float, target: np.ndarray, rgb_t: np.ndarray, pose_t: np.ndarray) -> None:
        """Add frame t's ``target`` points (first-frame coordinates, refined motion ``M`` with ``fitness``), if due.

        ``rgb_t``: frame t (H, W, 3) uint8; ``pose_t``: its ``T_first_from_t``.
        """
        turned = np.degrees(geodesic_angle(M[:3, :3], self.reference[:3, :3]))
        if fitness < self.min_fitness or not len(target) or turned < self.turn_deg:
            return
        P = transform_points(np.linalg.inv(M), target)
        inside = self.allowed(P)
        if inside.sum() < 10:
            return
        u, v, _ = pixel_index(project(transform_points(np.linalg.inv(pose_t), target[inside]), self.K), rgb_t.shape)
        rgb = rgb_t[v, u].astype(np.float64) / 255.0
        self.points, self.colors = np.concatenate([self.points, P[inside]]), np.concatenate([self.colors, rgb])
        self.cloud = make_cloud(self.points, self.colors, voxel=self.voxel, normal_radius=self.normal_radius)
        self.reference = M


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
