"""What the motion stage (:mod:`~egotraj_builders.stages.motion`) reads besides the clip, and what it returns.

Frames: first-frame camera coordinates (OpenCV axes, metres); poses ``T_first_from_t``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from egotraj_builders.stages.track import Tracks


@dataclass
class MotionInputs:
    """What the motion stage reads besides the clip.

    Attributes:
        mask: (H, W) first-frame object mask. depth: (T, H, W) metres (calibrated).
        tracks: the tracker's output. poses: (T, 4, 4) ``T_first_from_t``.
        dynamic: (T, H, W) other moving pixels (hands) to keep out of the refinement targets, if known.
        points, colors: (N, 3) first-frame object points (metres) and their RGB in [0, 1].
        symmetry: the first-frame cloud's rotational symmetry (:mod:`~egotraj_builders.stages.symmetry`), if known.
        depth_roughness: how far frame 0's depth bends the table beside the object (relative,
            :func:`~egotraj_builders.stages.support_plane.plane_roughness`; NaN: unknown): the depth's error there.
    """

    mask: np.ndarray
    depth: np.ndarray
    tracks: Tracks
    poses: np.ndarray
    dynamic: np.ndarray | None
    points: np.ndarray
    colors: np.ndarray
    symmetry: object = None
    depth_roughness: float = float("nan")


@dataclass
class MotionFit:
    """The result of the rigid-motion fit.

    ``motions`` (T, 4, 4) with ``p(t) = M(t) p(0)`` (None when the fit could not start: ``drop`` says why),
    per step ``track_kept`` (fraction of the first frame's tracked points), the number of first-frame points
    ``n_points``, per-step ``quality`` arrays, and ``support`` (T,): the refinement fitness where a
    refinement against the first frame was accepted (what pins a step whose tracks were lost), or None.
    ``refuted``: the motion showed that the object is not the surface of revolution its first-frame cloud
    was taken for (:attr:`~egotraj_builders.stages.motion.TrackedMotion.refute_share`); the fit is then that of
    an object that is not symmetric.
    """

    motions: np.ndarray | None
    track_kept: np.ndarray
    n_points: int
    quality: dict = field(default_factory=dict)
    support: np.ndarray | None = None
    drop: str | None = None
    refuted: bool = False
