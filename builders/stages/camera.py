"""Stage 3, trajectory projection: the camera's motion, ``T_first_from_t``, that carries tracks into frame 0.

``given`` takes metric poses from outside the images (Aria MPS, HOT3D's headset, ``--camera-poses``);
``registration`` estimates them from RGB-D point clouds (FPFH + RANSAC + colored ICP,
:mod:`egotraj_builders.stages.registration`); ``auto`` (the ``egotraj`` preset's) takes the clip's poses where
it has them and registers where it has none. Both return :class:`CameraMotion`; ``metric`` says whether the
poses are metric and independent of the depth, which lets the depth calibration measure the plane's distance.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Literal

import numpy as np
from egotraj_builders.stages.registration import PRESETS, register_sequence


@dataclass
class CameraMotion:
    """Poses (T, 4, 4) ``T_first_from_t`` (metres), per-step fitness and inlier RMSE (m), and provenance.

    ``source``: ``given`` (poses from outside the images) or ``registration`` (estimated from the depth).
    """

    poses: np.ndarray
    fitness: np.ndarray
    rmse: np.ndarray
    metric: bool
    source: str = "given"


def dynamic_masks(uv: np.ndarray, visible: np.ndarray, shape: tuple[int, int], dilate: int) -> np.ndarray:
    """(T, H, W) masks of the tracked points' convex hull per frame, dilated by ``dilate`` pixels."""
    import cv2

    T = uv.shape[0]
    out = np.zeros((T, *shape), bool)
    k = np.ones((2 * dilate + 1,) * 2, np.uint8)
    for t in range(T):
        p = uv[t][visible[t]]
        if len(p) >= 3:
            m = np.zeros(shape, np.uint8)
            cv2.fillConvexPoly(m, cv2.convexHull(p.astype(np.float32)).astype(np.int32), 1)
            out[t] = cv2.dilate(m, k) > 0
    return out


class GivenCameraPoses:
    """Camera poses supplied with the clip (``clip.camera_poses``): metric, fitness 1."""

    def __init__(self):
        """No parameters."""

    def estimate(self, clip, depth=None, dynamic=None, progress=None) -> CameraMotion:
        """The clip's poses; ``ValueError`` when it has none."""
        if clip.camera_poses is None:
            raise ValueError("camera backend 'given' needs camera poses (Aria MPS, HOT3D, --camera-poses FILE)")
        n = clip.n_frames
        return CameraMotion(np.asarray(clip.camera_poses, float), np.ones(n), np.zeros(n), metric=True)


class RegistrationCamera:
    """RGB-D registration with a named preset (``egotraj``, ``paper``, ``release``) and field overrides.

    Every argument but ``preset`` replaces that field of the preset's
    :class:`~egotraj_builders.stages.registration.RegistrationParams` (metres, iterations); ``None`` keeps it.
    """

    def __init__(self, *, preset: Literal["egotraj", "paper", "release"] = "egotraj",
                 strategy: Literal["keyframe", "chain"] | None = None, icp_voxels: list[float] | None = None,
                 icp_dist_factor: float | None = None, icp_iterations: int | None = None,
                 icp_relative: float | None = None, kernel_k: float | None = None, global_voxel: float | None = None,
                 fpfh_radius: float | None = None, ransac_distance: float | None = None,
                 ransac_iterations: int | None = None, ransac_confidence: float | None = None,
                 always_global: bool | None = None, min_fitness: float | None = None,
                 depth_trunc: float | None = None):
        """The preset's parameters with the given fields replaced."""
        given = dict(locals())
        over = {f.name: given[f.name] for f in fields(PRESETS[preset]) if given.get(f.name) is not None}
        if "icp_voxels" in over:
            over["icp_voxels"] = tuple(over["icp_voxels"])
        self.preset, self.params = preset, replace(PRESETS[preset], **over)

    def estimate(self, clip, depth=None, dynamic=None, progress=None) -> CameraMotion:
        """Register every frame (see ``register_sequence``); not metric (the depth sets the scale)."""
        if depth is None:
            raise ValueError("camera registration needs depth (from the depth stage)")
        poses, fit, rmse = register_sequence(clip.rgb, depth, clip.K, dynamic, self.params, progress)
        return CameraMotion(poses, fit, rmse, metric=False, source="registration")


class AutoCamera(RegistrationCamera):
    """The clip's own camera poses where it has them (Aria MPS, HOT3D, ``--camera-poses``), else registration.

    Poses from outside the images are metric and independent of the depth: the scale of the trajectory and the
    depth calibration's plane distance then come from them, not from a monocular estimate. The arguments are
    registration's (:class:`RegistrationCamera`), used for clips without poses.
    """

    def estimate(self, clip, depth=None, dynamic=None, progress=None) -> CameraMotion:
        """``given`` where ``clip.camera_poses`` exists, else ``registration``."""
        if clip.camera_poses is not None:
            return GivenCameraPoses().estimate(clip)
        return super().estimate(clip, depth, dynamic, progress)
