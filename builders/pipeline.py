"""The extraction pipeline: a clip -> a 6DoF object trajectory in first-frame camera coordinates.

:func:`extract` runs the stages of the paper (§3.1) in order, each a backend from its registry
(:mod:`egotraj_builders.registry`), and times each: description, object and rigidity, temporal localisation
(the clip is cut to the span), segmentation, depth, tracking, camera motion, depth calibration, motion
(rotation and position), curation. It holds no backend-specific logic: what differs between sources
(Ego-Exo4D, HOT3D, a clip directory) is only which backends their configs name.
"""

from __future__ import annotations

import re
import time
from contextlib import contextmanager
from dataclasses import dataclass, field, replace

import numpy as np
from egotraj_builders.clip import Clip
from egotraj_builders.config import PipelineConfig
from egotraj_builders.registry import REGISTRIES
from egotraj_builders.stages import curate
from egotraj_builders.stages.camera import dynamic_masks
from egotraj_builders.stages.clouds import fused_at_rest, inner_pixels_at, off_surface, surface_centroid
from egotraj_builders.stages.motion_records import MotionInputs
from egotraj_builders.stages.rotation import minimal_bbox
from egotraj_builders.stages.support_plane import plane_roughness
from egotraj_builders.stages.symmetry import lying_flat, rotational_symmetry

from egotraj_data.errors import EgoTrajError
from egotraj_data.geometry import backproject_depth, has_depth, matrix_to_quat, matrix_to_rotvec, transform_points

_ANSI = re.compile(r"\x1b\[[0-9;]*m")


class StageError(EgoTrajError, RuntimeError):
    """A stage failed on a clip; ``stage`` names it, the message says why (the cause is chained)."""

    def __init__(self, stage: str, message: str):
        """``stage``: the failing stage's name."""
        self.stage, self.message = stage, message
        super().__init__(f"{stage}: {message}")

    def __reduce__(self):
        """Pickle by the constructor's arguments: an error raised in a worker process reaches the caller whole."""
        return type(self), (self.stage, self.message), self.__dict__


@dataclass
class Extraction:
    """Pipeline output. Arrays are in first-frame camera coordinates (OpenCV axes), metres, radians.

    ``clip`` is the clip after localisation (the frames the trajectory covers), ``depth0`` the depth stage's
    estimate of its first frame (before calibration), ``description`` the action text used.
    """

    positions: np.ndarray | None = None  # (T, 3)
    rotvecs: np.ndarray | None = None  # (T, 3)
    quaternions: np.ndarray | None = None  # (T, 4) scalar-last
    camera_poses: np.ndarray | None = None  # (T, 4, 4) T_first_from_t
    init_bbox: np.ndarray | None = None  # (8, 3)
    points: np.ndarray | None = None  # (N, 6) first-frame object cloud xyz + rgb in [0, 1]
    mask: np.ndarray | None = None
    depth0: np.ndarray | None = None
    clip: Clip | None = None
    description: str = ""
    quality: dict = field(default_factory=dict)
    object_name: str | None = None
    is_rigid: bool | None = None
    seg_score: float = float("nan")
    dropped: curate.Drop | None = None
    timings: dict = field(default_factory=dict)  # seconds per stage
    calibration: object = None  # stages.support_plane.PlaneCalibration when the calibrate stage ran one
    symmetry: object = None  # stages.symmetry.Symmetry of the first-frame object cloud

    def to_json(self) -> dict:
        """The ``egotraj extract`` output document (lists, with conventions spelled out)."""
        out = {k: None if getattr(self, k) is None else np.asarray(getattr(self, k)).tolist()
               for k in ("positions", "rotvecs", "quaternions", "camera_poses", "init_bbox")}
        out["frames"] = [] if self.clip is None else self.clip.frames.tolist()
        out["times"] = [] if self.clip is None else self.clip.times.tolist()
        out["quality"] = {k: np.asarray(v).tolist() if isinstance(v, np.ndarray) else v
                          for k, v in self.quality.items()}
        if self.symmetry is not None:
            out["quality"]["symmetry"] = self.symmetry.quality
            out["quality"]["symmetry_axis"] = self.symmetry.axis.tolist()
        out.update(action=self.description, object_name=self.object_name, is_rigid=self.is_rigid,
                   seg_score=self.seg_score,
                   dropped=None if self.dropped is None else {"stage": self.dropped.stage,
                                                              "reason": self.dropped.reason},
                   conventions={"frame": "first-frame camera, OpenCV axes (x right, y down, z forward)",
                                "units": "metres, radians", "quaternion": "xyzw (scalar-last)",
                                "camera_poses": "T_first_from_t", "times": "seconds, source clock"})
        return out


@contextmanager
def _stage(res: Extraction, name: str, cfg: PipelineConfig | None = None):
    """Time a stage into ``res.timings``; any error inside becomes a :class:`StageError` naming it."""
    t0 = time.perf_counter()
    try:
        yield
    except StageError:
        raise
    except Exception as e:
        backend = f" ({getattr(cfg, name).backend})" if cfg is not None and hasattr(cfg, name) else ""
        msg = _ANSI.sub("", str(e)).strip()  # Open3D colours its errors
        raise StageError(f"{name}{backend}", msg if isinstance(e, EgoTrajError) else f"{type(e).__name__}: {msg}") from e
    finally:
        res.timings[name] = res.timings.get(name, 0.0) + time.perf_counter() - t0


def _backend(cfg: PipelineConfig, stage: str):
    sc = getattr(cfg, stage)
    return REGISTRIES[stage].create(sc.backend, sc.params)


def localize(clip: Clip, cfg: PipelineConfig, res: Extraction | None = None) -> tuple[Clip, Extraction]:
    """The first stages: description, object name and rigidity, and the span; returns the cut clip.

    ``res.dropped`` is set when the object is not rigid (nothing after this should run then).
    """
    res = res or Extraction()
    with _stage(res, "describe", cfg):
        desc = _backend(cfg, "describe").describe(clip)
    res.description = desc.text
    with _stage(res, "rigidity", cfg):
        res.object_name, res.is_rigid = _backend(cfg, "rigidity").classify(desc.text, clip.object_name)
    clip = replace(clip, action=desc.text, object_name=res.object_name)
    if res.is_rigid is False:
        res.dropped = curate.Drop("rigidity", f"'{res.object_name}' is not rigid")
        return clip, res
    with _stage(res, "localize", cfg):
        start, end = _backend(cfg, "localize").localize(clip, desc)
        if (start, end) != (float(clip.times[0]), float(clip.times[-1])):
            clip = clip.in_span(start, end, lead_in_s=cfg.lead_in_s)
    return clip, res


def object_pixels(depth0: np.ndarray, mask: np.ndarray, *, flying_rel: float = 0.0,
                  flying_window: int = 5) -> np.ndarray:
    """(H, W) bool: the pixels of ``mask`` with depth (metres) that the first frame's object cloud is made of.

    With ``flying_rel > 0`` less the flying pixels (:func:`~egotraj_builders.stages.clouds.off_surface`, see
    ``PipelineConfig.flying_rel``).
    """
    sel = mask & has_depth(depth0)
    if flying_rel > 0:
        sel &= ~off_surface(depth0, mask, window=flying_window, rel=flying_rel)
    return sel


def object_cloud(clip: Clip, depth0: np.ndarray, mask: np.ndarray, *, flying_rel: float = 0.0,
                 flying_window: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) first-frame object points (metres, first-frame camera) and their RGB in [0, 1], in pixel order.

    The pixels of :func:`object_pixels`.
    """
    pts, _ = backproject_depth(depth0, clip.K)
    sel = object_pixels(depth0, mask, flying_rel=flying_rel, flying_window=flying_window)
    return pts[sel], clip.rgb[0][sel].astype(np.float64) / 255.0


def sample_cloud(pts: np.ndarray, rgb: np.ndarray, n: int) -> np.ndarray:
    """Exactly ``n`` points (xyz + rgb, float32): a deterministic subsample, or repeats if fewer."""
    idx = np.linspace(0, len(pts) - 1, n).round().astype(int) if len(pts) else np.zeros(0, int)
    return np.concatenate([pts[idx], rgb[idx]], axis=1).astype(np.float32)


def extract(clip: Clip, cfg: PipelineConfig, *, progress=None) -> Extraction:
    """Run every stage on ``clip``; a curation drop is reported in ``Extraction.dropped``, not raised.

    A stage that fails raises :class:`StageError` naming it.
    """
    clip, res = localize(clip, cfg)
    res.clip = clip
    if res.dropped is not None:
        return res
    with _stage(res, "segment", cfg):
        seg = _backend(cfg, "segment").segment(clip, res.object_name)
    res.mask, res.seg_score = seg.mask, seg.score
    with _stage(res, "depth", cfg):
        depth, lead_depth = _depth(clip, cfg)
    res.depth0 = depth[0]
    with _stage(res, "track", cfg):
        tracks = _backend(cfg, "track").track(clip, seg.mask, depth)
    with _stage(res, "camera", cfg):
        dynamic = dynamic_masks(tracks.uv, tracks.visible, seg.mask.shape, cfg.dynamic_dilate_px)
        dynamic[0] |= seg.mask
        if seg.dynamic is not None:
            dynamic |= seg.dynamic
        cam = _backend(cfg, "camera").estimate(clip, depth, dynamic, progress)
    with _stage(res, "calibrate", cfg):
        depth, res.calibration = _backend(cfg, "calibrate").calibrate(clip, depth, cam, dynamic, seg.mask)
    with _stage(res, "motion", cfg):
        sel = object_pixels(depth[0], seg.mask, flying_rel=cfg.flying_rel, flying_window=cfg.flying_window)
        pts0, rgb0 = object_cloud(clip, depth[0], sel)
        rest = _rest_depth(clip, cam.metric, lead_depth, depth[0], res.depth0, seg.mask)
        plane = getattr(res.calibration, "plane", None)
        rough = float("nan") if plane is None else plane_roughness(res.depth0, clip.K, plane, seg.mask)
        res.symmetry, shape = _symmetry(plane, rough, pts0, cfg.curate.plane_contact_m,
                                        _rest_cloud(clip, cfg, rest, seg.mask))
        fit = _backend(cfg, "motion").fit(clip, MotionInputs(seg.mask, depth, tracks, cam.poses, seg.dynamic,
                                                              pts0, rgb0, shape, rough))
        if fit.refuted:  # the motion showed the shape is no surface of revolution after all
            res.symmetry = replace(res.symmetry, quality="ok", axis=np.zeros(3), point=None, tight=None)
        if fit.motions is not None:
            _fill_trajectory(res, fit.motions, _centroid(clip, cfg, depth[0], seg.mask, sel, rest), pts0, rgb0,
                             cam.poses, cfg.n_points)
    if fit.motions is None:
        res.dropped = curate.Drop("track", fit.drop)
        return res
    res.quality = {"reg_fitness": cam.fitness, "reg_rmse": cam.rmse, "camera_source": cam.source,
                   "track_kept": fit.track_kept, **fit.quality}
    _calibration_quality(res)
    res.dropped = _curate(res, cfg, fit, cam.fitness, depth[0], pts0)
    return res


def _curate(res: Extraction, cfg: PipelineConfig, fit, reg_fitness: np.ndarray, depth0: np.ndarray,
            pts0: np.ndarray) -> curate.Drop | None:
    """Curation of an extraction whose motion was fitted (``fit``: the motion stage's MotionFit).

    Records ``quality["plane_share"]`` where the calibration found the support plane, and ``quality["in_view"]``.
    ``depth0``: frame 0's calibrated depth (metres); ``pts0``: its object points (first-frame camera).
    """
    plane = getattr(res.calibration, "plane", None)
    if plane is not None:  # where the object lies on the table, the table's points fit it in many poses
        res.quality["plane_share"] = curate.plane_share(pts0, fit.motions, plane, cfg.curate.plane_contact_m)
    res.quality["in_view"] = curate.in_view(pts0, fit.motions, res.camera_poses, res.clip.K, res.mask.shape)
    return curate.check(is_rigid=res.is_rigid, seg_score=res.seg_score, mask=res.mask, track_kept=fit.track_kept,
                        n_points=fit.n_points, reg_fitness=reg_fitness, cfg=cfg.curate, refine_fitness=fit.support,
                        plane_share=res.quality.get("plane_share"),
                        pose_disagreement=res.quality.get("pose_disagreement_deg"),
                        inner_pixels=None if cfg.curate.min_inner_pixels is None else inner_pixels_at(depth0, res.mask),
                        view=res.quality["in_view"])


def _depth(clip: Clip, cfg: PipelineConfig) -> tuple[np.ndarray, np.ndarray | None]:
    """The clip's depth (T, H, W) metres, and its lead-in's where the symmetry mark or the centroid can use it.

    ``cfg.symmetry_lead_in``, ``cfg.centroid_lead_in``; the lead-in's needs metric camera poses (else None).
    """
    backend = _backend(cfg, "depth")
    usable = ((cfg.symmetry_lead_in or cfg.centroid_lead_in) and clip.lead_in_poses is not None and clip.lead_in.n_frames
              and cfg.camera.backend != "registration")  # metric poses only
    return backend.estimate(clip), backend.estimate(clip.lead_in) if usable else None


def _rest_depth(clip: Clip, metric: bool, lead_depth: np.ndarray | None, depth0: np.ndarray, raw0: np.ndarray,
                mask: np.ndarray) -> np.ndarray | None:
    """(H, W) metres: frame 0's depth of the object fused with the lead-in's, calibrated; None without a lead-in.

    The object is at rest in the lead-in while the head moves (:func:`~egotraj_builders.stages.clouds.fused_at_rest`,
    with the clip's metric camera poses). The estimates ``raw0`` (frame 0) and ``lead_depth`` have not been
    calibrated; the fused depth takes the calibration's own correction at each pixel (``depth0 / raw0``, its
    median on the object where ``raw0`` has none), so that it is in the scale of the first-frame cloud.
    """
    if lead_depth is None or not metric:
        return None
    fused = fused_at_rest(raw0, lead_depth, clip.K, clip.lead_in_poses, mask)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = depth0 / raw0
    ok = mask & np.isfinite(ratio)
    if not ok.any():
        return None
    return fused * np.where(np.isfinite(ratio), ratio, np.median(ratio[ok]))


def _rest_cloud(clip: Clip, cfg: PipelineConfig, rest: np.ndarray | None, mask: np.ndarray) -> np.ndarray | None:
    """(N, 3) first-frame object points of the fused depth ``rest`` (:func:`_rest_depth`) for the symmetry mark.

    None without it, or with ``cfg.symmetry_lead_in`` off.
    """
    if rest is None or not cfg.symmetry_lead_in:
        return None
    sel = object_pixels(rest, mask, flying_rel=cfg.flying_rel, flying_window=cfg.flying_window)
    return object_cloud(clip, rest, sel)[0]


def _centroid(clip: Clip, cfg: PipelineConfig, depth0: np.ndarray, mask: np.ndarray, sel: np.ndarray,
              rest: np.ndarray | None) -> np.ndarray:
    """c0 (3,): the centroid of the surface that frame 0's whole mask shows (metres, first-frame camera).

    :func:`~egotraj_builders.stages.clouds.surface_centroid` of the calibrated ``depth0`` and its measured
    pixels ``sel``. With ``cfg.centroid_lead_in`` and the fused depth ``rest`` (:func:`_rest_depth`), a mask
    pixel frame 0 has no depth for takes the lead-in's depth of the same point (the object at rest), and a
    pixel still without one that of the nearest measured pixel.
    """
    if rest is not None and cfg.centroid_lead_in:
        depth0 = np.where(np.isfinite(depth0) | ~mask, depth0, rest)
        sel = object_pixels(depth0, mask, flying_rel=cfg.flying_rel, flying_window=cfg.flying_window)
    return surface_centroid(depth0, mask, sel, clip.K)


def _symmetry(plane: tuple[np.ndarray, float] | None, rough: float, pts0: np.ndarray, contact_m: float,
              rest: np.ndarray | None = None):
    """The symmetry the sample is marked with, and the one the motion stage fits a turn about.

    ``plane``: the support plane ``(n, d)`` (first-frame coordinates) or None; ``rough``: how far frame 0's depth
    bends the table beside the object (:func:`~egotraj_builders.stages.support_plane.plane_roughness`; NaN:
    unknown); ``pts0``: the first frame's object points. ``contact_m``: within this distance (metres) of the
    support plane a point lies on it (:func:`lying_flat`).
    ``rest``: the first-frame object points of the depth fused over the lead-in (:func:`_rest_cloud`), or None.
    The mark is taken on them where given (``PipelineConfig.symmetry_lead_in``); the motion's test keeps the
    first frame's own cloud, which the motion is fitted to.

    The mark allows for how far the depth bends the table beside the object (``roughness``): a bent can is
    still a can, and its turn about the axis is no more observable from its shape. The motion's special
    treatment of a surface of revolution (a revolved surface model, the depth's check of the turn) needs the
    cloud to fit one tightly, so it takes the test without that allowance. On the tuning list at 3.5 % and 5 %
    depth error, giving it the wider test too marked 13/14 and 7/13 symmetric objects instead of 9/14 and
    2/13, but took their rotation off the axis from 2.63° to 2.97° and from 4.30° to 4.84°.
    """
    normal = None if plane is None else plane[0]

    def test(pts):
        mark = rotational_symmetry(pts, normal, roughness=rough)
        if plane is None:
            return mark
        # an object lying flat on the table is symmetric, if at all, about the table's normal
        return lying_flat(mark, float(curate.plane_share(pts, np.eye(4)[None], plane, contact_m)[0]), normal)

    own = test(pts0)
    return (own if rest is None else test(rest)), own.tight or own


def _fill_trajectory(res: Extraction, M: np.ndarray, c0: np.ndarray, pts0, rgb0, poses, n_points: int) -> None:
    """Positions ``M(t) c0``, rotations ``R_M(t)``, the box and the cloud, from motions ``M`` (T, 4, 4).

    ``c0`` (3,): the first-frame object surface's centroid (:func:`~egotraj_builders.stages.clouds.surface_centroid`).
    """
    res.positions = transform_points(M, c0[None])[:, 0]
    res.rotvecs = matrix_to_rotvec(M[:, :3, :3])
    res.quaternions = matrix_to_quat(M[:, :3, :3])
    res.camera_poses = poses
    res.init_bbox = minimal_bbox(pts0)
    res.points = sample_cloud(pts0, rgb0, n_points)


def _calibration_quality(res: Extraction) -> None:
    """Per step 1 where the support-plane calibration rescaled the depth, and whose scale the depth has."""
    if res.calibration is None:
        return
    res.quality["depth_calibrated"] = res.calibration.applied.astype(np.float32)
    res.quality["depth_scale"] = res.calibration.scale  # "first", "plane", "photometric" or "none"
    if res.calibration.photometric is not None:  # the metric plane fit: pixels, frames, rel_sd, change
        res.quality["photometric_plane"] = res.calibration.photometric
    if res.calibration.object_scale is not None:  # the object's own scale from the lead-in
        res.quality["object_scale"] = res.calibration.object_scale
