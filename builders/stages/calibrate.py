"""Stage 3b, depth calibration against the support plane (this project's addition; see ``support_plane.py``).

``plane`` rescales each frame's depth near the object so the table it stands on is where the camera poses
put it (metric when the poses are, :class:`~egotraj_builders.stages.camera.CameraMotion` ``.metric``); ``none``
leaves the depth as estimated. Both return ``(depth, PlaneCalibration or None)``.
"""

from __future__ import annotations

from typing import ClassVar, Literal


class SupportPlaneCalibration:
    """:func:`~egotraj_builders.stages.support_plane.calibrate_to_plane` with these keyword arguments.

    ``scale="auto"`` measures the plane's distance photometrically when the camera poses are metric
    (given), and keeps frame 0's scale otherwise; see that function for every parameter (pixels, metres,
    fractions).
    """

    NESTED_PARAMS: ClassVar[dict] = {"photometric": "egotraj_builders.stages.photometric_plane:photometric_plane"}

    def __init__(self, *, scale: Literal["auto", "first", "plane", "photometric"] = "auto", ring_px: int = 20,
                 gap_px: int = 4, band: float = 0.05, min_pixels: int = 300, min_support: float = 0.5,
                 max_correction: float = 0.1, plane_ring_px: int = 40, photometric: dict | None = None):
        """Keep the parameters for :func:`calibrate_to_plane`."""
        self.kwargs = dict(scale=scale, ring_px=ring_px, gap_px=gap_px, band=band, min_pixels=min_pixels,
                           min_support=min_support, max_correction=max_correction, plane_ring_px=plane_ring_px,
                           photometric=photometric)

    def calibrate(self, clip, depth, camera, dynamic):
        """Calibrated depth (T, H, W) metres and the :class:`PlaneCalibration`."""
        from egotraj_builders.stages.support_plane import calibrate_to_plane

        return calibrate_to_plane(depth, clip.K, camera.poses, dynamic, images=clip.rgb, metric_poses=camera.metric,
                                  **self.kwargs)


class NoCalibration:
    """The depth as estimated."""

    def __init__(self):
        """No parameters."""

    def calibrate(self, clip, depth, camera, dynamic):
        """``(depth, None)``."""
        return depth, None
