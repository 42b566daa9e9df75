"""What the pipeline works on: a typed :class:`Clip` (and its optional synthetic :class:`Truth`).

A clip is a short video window: frames, intrinsics, the time of each frame, and whatever the raw data
knows about it (sensor depth, a first-frame object mask, metric camera poses, object poses, the action
description). Readers build clips from raw datasets; :mod:`egotraj_builders.clip_dir` reads and writes the
clip-directory contract of ``egotraj extract``. Stages never read anything that is not a field here.

Conventions: images (T, H, W, 3) uint8 RGB; depth (T, H, W) float32 metres, NaN = no measurement; poses
``T_first_from_t`` (T, 4, 4), metres, OpenCV camera axes (x right, y down, z forward); times in seconds on
the source's clock.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from egotraj_data.errors import EgoTrajError
from egotraj_data.geometry import se3_inverse


class ClipError(EgoTrajError, ValueError):
    """Unusable clip input; the message names the file (and the field)."""


@dataclass(frozen=True)
class Truth:
    """Synthetic ground truth of a clip: read only by oracle backends and accuracy benchmarks.

    Attributes:
        depth: (T, H, W) exact depth, metres, NaN = nothing hit.
        instances: (T, H, W) uint8 instance ids (0 = background).
        object_instance: instance id of the manipulated object.
        hand_instance: instance id of the hand, if there is one.
        span: the action's true ``(start_s, end_s)`` on the clip's clock.
        text: the action's description as generated.
    """

    depth: np.ndarray | None = None
    instances: np.ndarray | None = None
    object_instance: int | None = None
    hand_instance: int | None = None
    span: tuple[float, float] | None = None
    text: str | None = None

    @property
    def mask(self) -> np.ndarray | None:
        """(H, W) bool: the manipulated object in the first frame."""
        if self.instances is None or self.object_instance is None:
            return None
        return self.instances[0] == self.object_instance

    @property
    def dynamic(self) -> np.ndarray | None:
        """(T, H, W) bool: the hand's pixels per frame (other moving things), if known."""
        if self.instances is None or self.hand_instance is None:
            return None
        return self.instances == self.hand_instance

    def select(self, idx: np.ndarray) -> Truth:
        """The truth of frames ``idx`` (indices into the clip)."""
        return replace(self, depth=None if self.depth is None else self.depth[idx],
                       instances=None if self.instances is None else self.instances[idx])


@dataclass(frozen=True)
class Clip:
    """A loaded clip. See the module docstring for units and frames.

    Attributes:
        rgb: (T, H, W, 3) uint8 RGB frames, undistorted pinhole images.
        K: (3, 3) pinhole intrinsics of those frames, pixels.
        times: (T,) seconds of each frame on the source's clock.
        frames: (T,) int index of each frame in the source video.
        fps: sampling rate of the clip (Hz).
        depth: (T, H, W) float32 sensor depth, metres, NaN = none; None when the source has none.
        mask: (H, W) bool first-frame mask of the manipulated object, when the source has one.
        masks: (T, H, W) bool per-frame masks of the object, when the source has them (HOT3D's modal
            masks); a selection's ``mask`` is then its first frame's.
        T_world_camera: (T, 4, 4) camera poses in metres from outside the images (Aria MPS, HOT3D's
            headset, ``camera_poses.json``) in any fixed world frame; None when the camera motion must be
            estimated. :attr:`camera_poses` gives them as ``T_first_from_t``.
        T_world_object: (T, 4, 4) ground-truth poses of the manipulated object in the same world frame
            (HOT3D), metres; None otherwise. :attr:`object_poses` gives them in the first camera frame.
        action: the action description ("C picks up the mug."), "" when unknown.
        object_name: the manipulated object's name, when known.
        timestamp: the description's time on the source's clock, when it is a point in time.
        box: a prompt box ``[x1, y1, x2, y2]`` (pixels) around the object in the first frame.
        interaction_box: a hand-object detector's box of the interacted object in the first frame.
        root: the directory the clip came from, for messages and side files.
        key: the sample key the clip becomes (``egotraj_data`` key rules), when it comes from a build.
        take: the take (Ego-Exo4D take uid, HOT3D sequence) the clip is cut from.
        truth: synthetic ground truth (oracle backends only).
        lead_in: the frames just before the action's span, when kept (``PipelineConfig.lead_in_s``, or a
            clip directory's ``lead_in_frames``): the object is at rest there while the head moves, which
            makes the object's own depth scale observable (``stages/object_scale.py``). Same source, clock
            and world frame; no mask, no lead-in of its own.
    """

    rgb: np.ndarray
    K: np.ndarray
    times: np.ndarray
    frames: np.ndarray
    fps: float = 20.0
    depth: np.ndarray | None = None
    mask: np.ndarray | None = None
    masks: np.ndarray | None = None
    T_world_camera: np.ndarray | None = None
    T_world_object: np.ndarray | None = None
    action: str = ""
    object_name: str | None = None
    timestamp: float | None = None
    box: tuple[float, float, float, float] | None = None
    interaction_box: tuple[float, float, float, float] | None = None
    root: Path | None = None
    key: str | None = None
    take: str | None = None
    truth: Truth | None = field(default=None, repr=False)
    lead_in: Clip | None = field(default=None, repr=False)

    @classmethod
    def from_frames(cls, rgb: np.ndarray, K: np.ndarray, *, fps: float = 20.0, **kw) -> Clip:
        """A clip of consecutive frames ``0..T-1`` at ``fps`` (times ``i / fps``)."""
        n = len(rgb)
        return cls(rgb, np.asarray(K, float), np.arange(n) / float(fps), np.arange(n), float(fps), **kw)

    @property
    def n_frames(self) -> int:
        """Number of frames T."""
        return len(self.rgb)

    @property
    def size(self) -> tuple[int, int]:
        """Image size ``(width, height)`` in pixels."""
        return self.rgb.shape[2], self.rgb.shape[1]

    def _to_first(self, poses: np.ndarray) -> np.ndarray:
        """``poses`` in the first camera frame; as they are when the world already is that frame (to 1e-9)."""
        first = self.T_world_camera[0]
        if np.abs(first - np.eye(4)).max() <= 1e-9:
            return poses
        return se3_inverse(first) @ poses

    @property
    def camera_poses(self) -> np.ndarray | None:
        """(T, 4, 4) ``T_first_from_t`` (identity at t = 0), metres, when the camera poses are given."""
        return None if self.T_world_camera is None else self._to_first(self.T_world_camera)

    @property
    def lead_in_poses(self) -> np.ndarray | None:
        """(F, 4, 4) ``T_first_from_k`` of the lead-in's frames, metres, when it and the clip have camera poses."""
        lead = self.lead_in
        if lead is None or lead.T_world_camera is None or self.T_world_camera is None:
            return None
        return self._to_first(lead.T_world_camera)

    @property
    def object_poses(self) -> np.ndarray | None:
        """(T, 4, 4) ``T_first_from_object``: the object's pose in the first camera frame, when given."""
        if self.T_world_object is None:
            return None
        if self.T_world_camera is None:
            raise ValueError("a clip with object poses needs camera poses (they share the world frame)")
        return self._to_first(self.T_world_object)

    def select(self, idx) -> Clip:
        """The clip restricted to frames ``idx`` (indices into it, increasing).

        The first-frame mask is the selection's first frame's when per-frame masks are known, and is kept
        only when the selection starts at frame 0 otherwise; so is the lead-in.
        """
        idx = np.asarray(idx, dtype=np.int64)
        if idx.ndim != 1 or not len(idx) or np.any(np.diff(idx) <= 0):
            raise ValueError(f"select needs increasing frame indices, got {idx.tolist()[:8]}")
        masks = None if self.masks is None else self.masks[idx]
        mask = masks[0] if masks is not None else (self.mask if idx[0] == 0 else None)

        def cut(a):
            return None if a is None else a[idx]

        return replace(self, rgb=self.rgb[idx], times=self.times[idx], frames=self.frames[idx], depth=cut(self.depth),
                       mask=mask, masks=masks, T_world_camera=cut(self.T_world_camera),
                       T_world_object=cut(self.T_world_object), lead_in=self.lead_in if idx[0] == 0 else None,
                       truth=None if self.truth is None else self.truth.select(idx))

    def in_span(self, start_s: float, end_s: float, *, lead_in_s: float = 0.0, tol: float = 1e-6) -> Clip:
        """The frames whose time lies in ``[start_s, end_s]``; at least 2 of them, else ValueError.

        With ``lead_in_s > 0`` the frames in ``[start_s - lead_in_s, start_s)`` become the result's
        :attr:`lead_in` (none there: the clip's own lead-in where the span starts at its first frame).
        """
        sel = np.flatnonzero((self.times >= start_s - tol) & (self.times <= end_s + tol))
        if len(sel) < 2:
            raise ValueError(f"span [{start_s:.2f}, {end_s:.2f}] s holds {len(sel)} frame(s) of the clip "
                             f"[{self.times[0]:.2f}, {self.times[-1]:.2f}] s; at least 2 are needed")
        out = self.select(sel)
        lead = np.flatnonzero((self.times >= start_s - lead_in_s - tol) & (self.times < self.times[sel[0]] - tol))
        if lead_in_s > 0 and len(lead):
            out = replace(out, lead_in=self._as_lead_in(lead))
        return out

    def _as_lead_in(self, idx) -> Clip:
        """Frames ``idx`` as a lead-in: no mask, no lead-in of their own."""
        return replace(self.select(idx), mask=None, masks=None, lead_in=None)

    def split_lead_in(self, n: int) -> Clip:
        """Frames ``n..`` as the clip and frames ``0..n-1`` as its :attr:`lead_in`.

        The mask is kept as the first action frame's (a clip directory's ``mask.png`` with ``lead_in_frames``).
        """
        if not 0 < n <= self.n_frames - 2:
            raise ValueError(f"lead_in_frames must leave at least 2 of the {self.n_frames} frames, got {n}")
        mask = self.mask if self.masks is None else self.masks[n]
        out = replace(self.select(np.arange(n, self.n_frames)), mask=mask)
        return replace(out, lead_in=self._as_lead_in(np.arange(n)))

    def with_lead_in(self) -> Clip:
        """The lead-in and the clip as one clip (what a clip directory with ``lead_in_frames`` holds).

        The mask stays the first action frame's; per-frame masks are dropped (the lead-in has none).
        """
        lead = self.lead_in
        if lead is None:
            return self

        def join(a, b):
            if a is None and b is None:
                return None
            if a is None or b is None:
                raise ValueError("the lead-in and the clip must both have, or both lack, depth / poses")
            return np.concatenate([a, b])

        return replace(self, rgb=join(lead.rgb, self.rgb), times=join(lead.times, self.times),
                       frames=join(lead.frames, self.frames), depth=join(lead.depth, self.depth), masks=None,
                       T_world_camera=join(lead.T_world_camera, self.T_world_camera),
                       T_world_object=join(lead.T_world_object, self.T_world_object), lead_in=None, truth=None)
