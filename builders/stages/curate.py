"""Stage 5, curation (paper appendix): decide whether a clip's trajectory is kept, and say why not.

Drops non-rigid objects, low segmentation confidence, objects out of frame in the observation, too
few tracked points (steps that neither the tracks nor the refinement pin), and failed registration. Each
drop names its stage and reason.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from egotraj_data.geometry import pixel_index, project, transform_points


@dataclass(frozen=True)
class Drop:
    """Why a clip was dropped: the stage that failed and a one-line reason."""

    stage: str
    reason: str


def out_of_frame(mask: np.ndarray, margin: int = 1) -> bool:
    """True when the object mask touches the image border (the object is cut off in the observation)."""
    m = np.asarray(mask, bool)
    return bool(m[:margin].any() or m[-margin:].any() or m[:, :margin].any() or m[:, -margin:].any())


def plane_share(points: np.ndarray, motions: np.ndarray, plane: tuple[np.ndarray, float], tol: float) -> np.ndarray:
    """(T,) share of the object's points within ``tol`` metres of the support plane, at every step.

    ``points`` (N, 3): the first frame's object points; ``motions`` (T, 4, 4): ``p(t) = M(t) p(0)``;
    ``plane``: ``(n, d)`` with ``n·X = d``. All in first-frame camera coordinates (metres); the plane does not
    move in them (the camera poses carry the table).
    """
    n, d = np.asarray(plane[0], float), float(plane[1])
    P = np.asarray(points, float)
    if not len(P):
        return np.zeros(len(motions))
    height = transform_points(np.asarray(motions, float), P) @ n - d  # (T, N) metres
    return (np.abs(height) <= tol).mean(1)


def in_view(points: np.ndarray, motions: np.ndarray, poses: np.ndarray, K: np.ndarray,
            size: tuple[int, int]) -> np.ndarray:
    """(T,) share of the object's points inside the image (and in front of the camera) at every step.

    ``points`` (N, 3): the first frame's object points; ``motions`` (T, 4, 4): ``p(t) = M(t) p(0)``; ``poses``
    (T, 4, 4): ``T_first_from_t``; all in first-frame camera coordinates (metres, OpenCV axes). ``K``: pinhole
    intrinsics; ``size``: (H, W) pixels.
    """
    P = np.asarray(points, float)
    if not len(P):
        return np.ones(len(motions))
    cam = np.linalg.inv(np.asarray(poses, float)) @ np.asarray(motions, float)  # (T, 4, 4): first frame -> camera t
    return pixel_index(project(transform_points(cam, P), K), size)[2].mean(1)  # never inside behind the camera


def _contradicted(disagreement, lost: np.ndarray, cfg) -> np.ndarray:
    """Steps with lost tracks where the pixels' fit is far off the refinement's pose (``cfg.step_disagreement``)."""
    lost = np.asarray(lost, bool)
    if disagreement is None or cfg.step_disagreement is None:
        return np.zeros(lost.shape, bool)
    d = np.asarray(disagreement, float)
    far = lost & np.isfinite(d) & (d > cfg.step_disagreement[0])  # NaN: not measured, no verdict
    return far if far.sum() >= cfg.step_disagreement[1] else np.zeros(lost.shape, bool)


def _pinned(refine_fitness, share, cfg, view=None, contradicted=None) -> np.ndarray:
    """Steps whose refinement against the first frame pins the pose (see :func:`check`)."""
    pinned = np.asarray(refine_fitness, float) >= cfg.min_refine_fitness
    if share is not None and cfg.max_plane_share is not None:
        pinned &= ~(np.asarray(share, float) >= cfg.max_plane_share)
    if view is not None and cfg.min_in_view is not None:
        pinned &= np.asarray(view, float) >= cfg.min_in_view
    if contradicted is not None:
        pinned &= ~contradicted
    return pinned


def _why_not_pinned(t: int, refine_fitness, share, cfg, view=None, contradicted=None, disagreement=None) -> str:
    if refine_fitness is None:
        return ""
    if view is not None and cfg.min_in_view is not None and float(view[t]) < cfg.min_in_view:
        return (f", and only {100 * float(view[t]):.0f}% of the object lies inside the image there "
                f"(< {100 * cfg.min_in_view:.0f}%): it is leaving the view, and the refinement cannot pin it")
    if float(refine_fitness[t]) < cfg.min_refine_fitness:
        return (f", and the refinement against the first frame is not tight there (fitness "
                f"{float(refine_fitness[t]):.2f} < {cfg.min_refine_fitness})")
    if contradicted is not None and contradicted[t]:
        return (f", and the pixels put the object {float(disagreement[t]):.1f} deg off the refinement's pose there "
                f"(more than {cfg.step_disagreement[0]} deg at {int(contradicted.sum())} steps without tracks, "
                f"{cfg.step_disagreement[1]} or more): the surface the refinement holds does not pin them")
    return (f", and the object lies on its support plane there ({100 * float(share[t]):.0f}% of its points within "
            f"{100 * cfg.plane_contact_m:.0f} cm of it), where the refinement cannot tell it from the table")


def check(*, is_rigid: bool | None, seg_score: float, mask: np.ndarray, track_kept: np.ndarray,
          n_points: int, reg_fitness: np.ndarray, cfg, refine_fitness: np.ndarray | None = None,
          plane_share: np.ndarray | None = None, pose_disagreement: np.ndarray | None = None,
          inner_pixels: float | None = None, view: np.ndarray | None = None) -> Drop | None:
    """The first failed check as a :class:`Drop`, or None if the clip is kept.

    ``cfg`` is a :class:`~egotraj_builders.config.CurationConfig`.

    A step counts as tracked when at least ``cfg.min_track_fraction`` of the first frame's tracked
    points survive there, or when the colored-ICP refinement against the first frame's object cloud was
    accepted there with fitness ``refine_fitness[t] >= cfg.min_refine_fitness`` (0 where it was not):
    then the object's surface itself pins the pose, as when a lid is opened or a bottle shaken faster
    than the 2D tracks can follow. Not where ``plane_share[t] >= cfg.max_plane_share`` (:func:`plane_share`):
    an object lying flat on the table (a spoon) has a surface that the table's points fit in many poses.
    Nor where less than ``cfg.min_in_view`` of the object lies inside the image (``view`` (T,), :func:`in_view`):
    it is leaving the image, and the surface the refinement holds at the border need not be its own.
    ``pose_disagreement`` (T,): degrees between the refinement's pose and the pixels' fit, NaN where
    not measured: their median (``cfg.max_pose_disagreement_deg``), and no step with lost tracks counts as pinned
    by the refinement where the pixels contradict it at such steps (``cfg.step_disagreement``), nor is a clip kept
    whose steps without tracks disagree by more than ``cfg.lost_disagreement_deg`` in the median. A clip whose
    refinement pins too few steps is dropped too
    (``cfg.min_pinned_share``; ``refine_fitness`` None: no refinement ran), and one with fewer than
    ``cfg.min_inner_pixels`` first-frame object pixels with depth inside the outline (``inner_pixels``, as at 448²:
    :func:`~egotraj_builders.stages.clouds.inner_pixels_at`; None: not counted).
    """
    if is_rigid is False:
        return Drop("rigidity", "the manipulated object is not rigid")
    if seg_score < cfg.min_seg_score:
        return Drop("segment", f"segmentation confidence {seg_score:.2f} < {cfg.min_seg_score}")
    if cfg.drop_out_of_frame and out_of_frame(mask):
        return Drop("segment", "object is out of frame in the observation (mask touches the border)")
    if n_points < cfg.min_points:
        return Drop("track", f"only {n_points} tracked points with depth (< {cfg.min_points})")
    if inner_pixels is not None and cfg.min_inner_pixels is not None and inner_pixels < cfg.min_inner_pixels:
        return Drop("depth", f"only {inner_pixels:.0f} of the object's pixels with depth (counted as at 448²) lie "
                             f"2 px or more inside its outline (< {cfg.min_inner_pixels}): its depth is read at its "
                             "edges, where an estimate mixes it with the background")
    kept = np.asarray(track_kept, float)
    untracked, contradicted = kept < cfg.min_track_fraction, None
    lost = untracked
    if refine_fitness is not None:
        contradicted = _contradicted(pose_disagreement, untracked, cfg)
        lost = untracked & ~_pinned(refine_fitness, plane_share, cfg, view, contradicted)
    if lost.any():
        t = int(np.flatnonzero(lost)[0])
        why = _why_not_pinned(t, refine_fitness, plane_share, cfg, view, contradicted, pose_disagreement)
        return Drop("track", f"only {100 * kept[t]:.0f}% of the points survive at step {t} "
                             f"(< {100 * cfg.min_track_fraction:.0f}%){why}")
    bad = np.flatnonzero(np.asarray(reg_fitness) < cfg.min_reg_fitness)
    if bad.size:
        return Drop("camera", f"registration failed at step {int(bad[0])} (fitness "
                              f"{float(reg_fitness[bad[0]]):.2f} < {cfg.min_reg_fitness})")
    return (_disagreement_drop(pose_disagreement, cfg.max_pose_disagreement_deg)
            or _disagreement_drop(pose_disagreement, cfg.lost_disagreement_deg, untracked)
            or _unpinned_drop(refine_fitness, cfg))


def _unpinned_drop(refine_fitness, cfg) -> Drop | None:
    """A :class:`Drop` where the refinement pins fewer than ``cfg.min_pinned_share`` of the steps after the first."""
    if cfg.min_pinned_share is None or refine_fitness is None or len(refine_fitness) < 2:
        return None
    share = float(np.mean(_pinned(refine_fitness, None, cfg)[1:]))  # the tightness alone: lying flat is not refused
    if share >= cfg.min_pinned_share:
        return None
    return Drop("motion", f"the refinement against the first frame is accepted at only {100 * share:.0f}% of the "
                          f"steps (< {100 * cfg.min_pinned_share:.0f}%): the motion rests on the 2D tracks alone")


def _disagreement_drop(disagreement, limit: float | None, lost: np.ndarray | None = None) -> Drop | None:
    """A :class:`Drop` where the shape and the pixels disagree on the pose by more than ``limit`` (median).

    The median over the measured steps, or, with ``lost`` (T,), over the measured steps without tracks (at least
    2), where the refinement alone pins the pose.
    """
    if disagreement is None or limit is None:
        return None
    d = np.asarray(disagreement, float)
    d = d[np.isfinite(d) & (True if lost is None else np.asarray(lost, bool))]
    if d.size < (1 if lost is None else 2) or float(np.median(d)) <= limit:
        return None
    where, what = ("", "the rotation is not pinned") if lost is None else \
        ("where the tracks are lost, ", "the surface the refinement holds there does not pin the rotation")
    return Drop("motion", f"{where}the refinement (the shape) and the pixels disagree on the pose by "
                          f"{float(np.median(d)):.2f} deg (median over {d.size} steps; > {limit}): {what}")
