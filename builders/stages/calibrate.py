"""Stage 3b, depth calibration against the support plane (this project's addition; see ``support_plane.py``).

``plane`` rescales each frame's depth near the object so the table it stands on is where the camera poses
put it (metric when the poses are, :class:`~egotraj_builders.stages.camera.CameraMotion` ``.metric``), then,
with metric poses and a lead-in (``Clip.lead_in``: frames before the action, the object at rest), by the
object's own metric scale (``object_scale.py``); ``none`` leaves the depth as estimated. Both return
``(depth, PlaneCalibration or None)``.
"""

from __future__ import annotations

from typing import ClassVar, Literal

import numpy as np


class SupportPlaneCalibration:
    """:func:`~egotraj_builders.stages.support_plane.calibrate_to_plane` with these keyword arguments.

    ``scale="auto"`` measures the plane's distance photometrically when the camera poses are metric
    (given), and keeps frame 0's scale otherwise; see that function for every parameter (pixels, metres,
    fractions). ``lead_in_scale``: measure the object's own depth scale in the lead-in
    (:func:`~egotraj_builders.stages.object_scale.object_scale`, with the keyword arguments ``object_scale``),
    where the poses are metric and the clip has a lead-in with camera poses; every frame's depth is then
    multiplied by :func:`~egotraj_builders.stages.object_scale.correction_field`. The fit is weighed against the
    plane's calibration by its errors and the depth's roughness beside the object
    (:func:`~egotraj_builders.stages.support_plane.plane_roughness`, passed as ``depth_roughness``; without a
    support plane, or with ``object_scale: {prior_sd: null}``, its tests refuse it). ``object_scale_spread``: how far
    the factor reaches from the object, in object radii (σ of its fall-off; None: everywhere). 3 (1 until stop
    32): a lifted or pushed object keeps the scale it was measured with over the few radii it moves, so the
    rigid fit does not compare a frame-0 shape with a rescaled one (tuning sets, GD obs at 2 % / exact: clip
    list 1.57 / 0.92° -> 1.53 / 0.83°, raw takes 3.71 / 2.70° -> 3.49 / 2.62°; ADE within 0.02 cm).
    """

    NESTED_PARAMS: ClassVar[dict] = {"photometric": "egotraj_builders.stages.photometric_plane:photometric_plane",
                                     "object_scale": "egotraj_builders.stages.object_scale:object_scale"}

    def __init__(self, *, scale: Literal["auto", "first", "plane", "photometric"] = "auto", ring_px: int = 20,
                 gap_px: int = 4, band: float = 0.05, min_pixels: int = 300, min_support: float = 0.5,
                 max_correction: float = 0.1, plane_ring_px: int = 40, photometric: dict | None = None,
                 lead_in_scale: bool = True, object_scale: dict | None = None, object_scale_spread: float | None = 3.0):
        """Keep the parameters for :func:`calibrate_to_plane` and :func:`object_scale`."""
        self.kwargs = dict(scale=scale, ring_px=ring_px, gap_px=gap_px, band=band, min_pixels=min_pixels,
                           min_support=min_support, max_correction=max_correction, plane_ring_px=plane_ring_px,
                           photometric=photometric)
        self.lead_in_scale, self.object_scale, self.object_scale_spread = lead_in_scale, object_scale, object_scale_spread

    def calibrate(self, clip, depth, camera, dynamic, mask=None):
        """Calibrated depth (T, H, W) metres and the :class:`PlaneCalibration`; ``mask``: the object in frame 0."""
        from egotraj_builders.stages.support_plane import calibrate_to_plane

        depth, cal = calibrate_to_plane(depth, clip.K, camera.poses, dynamic, images=clip.rgb,
                                        metric_poses=camera.metric, object0=mask, **self.kwargs)
        lead_poses = clip.lead_in_poses
        if not self.lead_in_scale or mask is None or not camera.metric or lead_poses is None:
            return depth, cal
        from egotraj_builders.stages.object_scale import correction_field, object_scale
        from egotraj_builders.stages.support_plane import plane_roughness

        poses = np.concatenate([np.eye(4)[None], lead_poses])
        lead = clip.lead_in
        rough = np.inf if cal.plane is None else plane_roughness(depth[0], clip.K, cal.plane, mask)  # NaN: unknown
        s, cal.object_scale = object_scale(np.concatenate([clip.rgb[:1], lead.rgb]), clip.K, poses, depth[0], mask,
                                           **{"depth_roughness": rough, **(self.object_scale or {})})
        if s is not None:
            depth = (depth * correction_field(mask, s, self.object_scale_spread)[None]).astype(np.float32)
        return depth, cal


class NoCalibration:
    """The depth as estimated."""

    def __init__(self):
        """No parameters."""

    def calibrate(self, clip, depth, camera, dynamic, mask=None):
        """``(depth, None)``."""
        return depth, None
