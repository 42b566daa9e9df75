"""Stage 4 from ground truth: the object's rigid motion from given object poses (HOT3D), no tracking.

``M(t) = O(t) O(0)⁻¹`` with ``O(t)`` the object's pose in first-frame camera coordinates (OpenCV axes, metres);
the result is the :class:`~egotraj_builders.stages.motion_records.MotionFit` the tracked motion returns.
"""

from __future__ import annotations

import numpy as np
from egotraj_builders.stages.motion_records import MotionFit, MotionInputs

from egotraj_data.geometry import se3_inverse


class GivenObjectPoses:
    """Motion from ground-truth object poses (``clip.object_poses``, HOT3D): ``M(t) = O(t) O(0)⁻¹``."""

    def __init__(self):
        """No parameters."""

    def fit(self, clip, x: MotionInputs) -> MotionFit:
        """The poses' relative motion; every step counts as tracked."""
        if clip.object_poses is None:
            raise ValueError("motion 'given' needs object poses (HOT3D ground truth, object_poses.json)")
        O = np.asarray(clip.object_poses, float)
        M = O @ se3_inverse(O[0])
        T = len(M)
        if len(x.points) < 4:
            return MotionFit(None, np.ones(T), len(x.points), drop=f"only {len(x.points)} object pixels with depth")
        return MotionFit(M, np.ones(T), len(x.points))
