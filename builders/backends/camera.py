"""Camera-motion backends: known poses, or RGB-D registration (``stages.registration``)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from egotraj_builders.stages.registration import PRESETS, register_sequence


class GivenCameraPoses:
    """Camera poses supplied with the clip (``--camera-poses``, Aria MPS, HOT3D headset poses)."""

    def __init__(self):
        pass

    def estimate(self, clip, dynamic=None, progress=None):
        if clip.camera_poses is None:
            raise ValueError("camera backend 'given' needs camera poses (--camera-poses FILE)")
        n = clip.n_frames
        return np.asarray(clip.camera_poses, float), np.ones(n), np.zeros(n)


class RegistrationCamera:
    """FPFH + RANSAC + colored-ICP registration with a named preset (``paper``, ``release``, ``egotraj``).

    Keyword overrides (e.g. ``icp_voxels=[0.03, 0.015]``) replace fields of the preset.
    """

    def __init__(self, *, preset: str = "egotraj", **overrides):
        if preset not in PRESETS:
            raise KeyError(f"unknown registration preset {preset!r}; known: {sorted(PRESETS)}")
        p = PRESETS[preset]
        unknown = sorted(set(overrides) - set(p.__dataclass_fields__))
        if unknown:
            raise TypeError(f"registration has no parameter(s) {unknown}")
        if "icp_voxels" in overrides:
            overrides["icp_voxels"] = tuple(overrides["icp_voxels"])
        self.preset, self.params = preset, replace(p, **overrides)

    def estimate(self, clip, dynamic=None, progress=None):
        if clip.depth is None:
            raise ValueError("camera registration needs depth (from the depth stage)")
        return register_sequence(clip.rgb, clip.depth, clip.K, dynamic, self.params, progress)
