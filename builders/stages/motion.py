"""Stage 4, rotation (and position) sequence: the object's rigid motion ``M(t)`` from frame 0 to frame t.

``tracks`` (default) is the paper's SVD step made robust: tracked points lifted to 3D with the depth and
carried into first-frame coordinates by the camera poses, a trimmed Kabsch fit per step (optionally PnP or
a joint 2D + weak-depth fit), each refined against the first frame's object cloud by colored ICP with a
Tukey kernel. ``given`` (:mod:`~egotraj_builders.stages.given_poses`) takes the motion from ground-truth
object poses (HOT3D). Both return :class:`MotionFit`; the pipeline turns ``M(t)`` into positions ``M(t) c0``
(``c0``: :func:`~egotraj_builders.stages.clouds.surface_centroid`, the centroid of the surface the first
frame's mask shows) and rotations ``R_M(t)``, all in first-frame camera coordinates (OpenCV axes, metres).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import partial
from typing import Literal

import numpy as np
from egotraj_builders.stages.clouds import facing_normals, make_cloud
from egotraj_builders.stages.motion_records import MotionFit, MotionInputs
from egotraj_builders.stages.photometric_plane import blurred_greys
from egotraj_builders.stages.refinement import GrowingModel, refine_step
from egotraj_builders.stages.rotation import robust_kabsch, step_start
from egotraj_builders.stages.symmetry import Symmetry
from egotraj_builders.stages.track import lift_tracks
from egotraj_builders.stages.turn_seen import least_seen_turn, pixel_spacing, turn_pin
from egotraj_builders.stages.twist import (
    depth_residual,
    keep_twist,
    occlusion_margin,
    photometric_cost,
    pose_by_photometry,
    pose_disagreement_deg,
    reprojection_px,
    revolved_surface,
    twist_by_photometry,
    twist_by_reprojection,
)
from scipy.spatial import cKDTree

from egotraj_data.geometry import geodesic_angle, se3, transform_points


@dataclass
class _Look:
    """What :class:`TrackedMotion`'s photometric turn keeps from one step of a clip to the next."""

    surface: tuple[np.ndarray, np.ndarray] | None = None  # revolved surface: points, normals (first-frame camera)
    source: tuple[np.ndarray, np.ndarray] | None = None  # first-frame object points, normals facing that camera
    key: tuple[int, np.ndarray] | None = None  # the key frame and the motion kept there
    frames: dict = field(default_factory=dict)  # frame index -> blurred grey frame and its gradients
    turned: list = field(default_factory=list)  # the steps where a turn about the axis was fitted ...
    refused: list = field(default_factory=list)  # ... and those of them where the depth refused it
    pins: dict = field(default_factory=dict)  # step -> how far a turn moves the points off the depth (px)
    disagree: dict = field(default_factory=dict)  # step -> the pixels' pose against the refinement's (degrees)
    seen: dict = field(default_factory=dict)  # step -> the turn pixels and depth see least (turn_seen.SeenTurn)
    occlusion: float = 0.03  # what lies this much in front of a point (relative) hides it (:func:`occlusion_margin`)


class TrackedMotion:
    """Motion from tracked points, each step refined against the first frame's object cloud.

    Args:
        motion_init, depth_rel_sigma: per-step fit: ``kabsch`` (3D tracks), ``pnp`` or ``joint`` (2D tracks + weak
            depth, the relative depth error assumed ``depth_rel_sigma``).
        depth_window: > 1: tracked points and refinement targets read a k x k NaN-aware median of depth.
        refine, refine_voxel: refine each step by colored ICP against the object's model (voxel, m).
        refine_lambda, refine_max_dist: colored ICP's weight of geometry against colour, for an object and a sphere
            (a number: both; a face's shading changes as it turns and pulls the colour, which alone holds a sphere's
            rotation: 0.99 and Open3D's 0.968), and its correspondence distance (m).
        refine_max_rmse, refine_min_fitness: a refinement is kept only below this inlier RMSE (m), above this fitness.
        window_margin_px: margin (pixels) around the predicted object of the window the targets come from.
        glide_start: refine each step from a second start too, the motion continued at the last step's velocity,
            and keep the tighter fit (:meth:`_refine_from`; not for a symmetric shape). Off: it kept held-out takes
            with lost tracks far off (raw 1070-1079, exact depth: 2.00 / 10.77° -> 5.25 / 54.90°).
        grow_deg: the refinement's model grows by frame t's points each time the object has turned this much (°)
            (:class:`~egotraj_builders.stages.refinement.GrowingModel`; None: frame 0's cloud). Tuning GD obs: raw
            exact 1.13 / 5.18° -> 0.90 / 1.86°, 2 % a box turned 100° kept at 2.85°, clip list 2 % 1.41 -> 1.37°.
        symmetric_twist: for an object whose shape is a surface of revolution (``MotionInputs.symmetry``), where
            the turn about its axis comes from, the refinement keeping the rest (which its geometry fixes):
            ``photometric`` (default: the turn at which frame t's pixels of the whole revolved surface best
            match frame t-1's, :func:`twist_by_photometry`; no tracks, chained; ``reprojection`` where the
            points make no revolved side, a flat lid), ``reprojection`` (the turn that best explains the 2D
            tracks of the first frame's points at t, :func:`twist_by_reprojection`: absolute, but the tracks
            slide along a stripe), ``tracks`` (the tracks' 3D increments chained from step to step) or
            ``refinement`` (as for any object; its geometry cannot see that turn and pulls it back towards
            the first frame's).
        refute_share: ``photometric``: where the depth refuses the turn (``twist_depth_ratio``) in this share of
            the steps or more, the object is not a surface of revolution after all (a spoon or a knife, whose
            cloud passed the symmetry test under noisy depth): the clip is fitted again as not symmetric
            (``MotionFit.refuted``). Tuning seeds at 2 %: no turn refused in 12 clips with a fitted turn (cans,
            bottles, bowls, a sphere, a mug with its handle out of sight), 12-26 % of those of the 4 marked spoons
            and knives (refitted: 8.1° -> 5.2° mean). Any share from 1 % to 12 % separates them; None: never.
        held_turn: ``(pixels, share)``: ``photometric``: the clip is fitted again as not symmetric, too, where the
            depth holds the turn (:func:`turn_pin` of the refinement's pose at least ``pixels``) at ``share`` of the
            steps with a turn fitted or more: a mug taken for a surface of revolution, its handle in view. Tuning
            sets (clip list, flips, raw takes 0-11; exact and 2 %): surfaces of revolution have at most 9 % of their
            steps at 0.65 px or more, the 5 mugs with a handle in view 41-100 %. Read with ``twist_depth_ratio``
            only (its distance); None: never.
        twist_key_deg: ``photometric``: the turn is measured against a key frame, not frame t-1, until the
            object has turned by this much (degrees) since it, so that increments too small to see from one
            frame to the next are not lost; 0: always frame t-1.
        twist_polish: ``photometric``: after the turn, a six-degree-of-freedom photometric fit of the revolved
            surface against the key frame and frame t-1 (:func:`pose_by_photometry`; the distance along the
            ray stays the refinement's). ``auto`` (default) keeps the fit's turn about the axis and the
            refinement's swing and position, unless the pixels contradict those (the refinement's pose costs
            four times the fit's) and then all of the fit; ``twist``: always the turn only; ``pose``: always
            all of it; ``none``: no fit.
        twist_depth_ratio: the depth's say over the turn (the pixels' turn and fit; the tracks' where the points
            make no revolved side). A candidate is kept only where it moves the first frame's points no farther
            from frame t's depth than this times the refinement's pose does (:func:`depth_residual`, RMS over the
            points facing the camera); else the next candidate (the whole fit, then the turn only), else the step
            as for an object that is not symmetric (``pose_polish_ratio``; the refinement where that is None, or
            for the tracks' turn). A turn about a true axis leaves that distance as it was; one of an object the
            symmetry test took for symmetric by mistake (a spoon under noisy depth) does not (the tracks' turn
            had no test until stop 34: diagnosis clip 1141 at 2 %, 45° -> 6.0°). 1.35: tuning seeds; None: no test.
        pose_polish_ratio: an object that is not symmetric: its refined pose is fitted to the pixels of frame
            0 and frame t-1 (:func:`pose_by_photometry`), and the fit is kept where the refinement's pose costs
            this many times the fit's and the depth does not contradict the fit (``twist_depth_ratio``). Noisy
            depth tilts a thin object (a knife) in the refinement; its pixels do not. 1.5 was chosen on tuning
            seeds (knives at 2 %: 2.8° -> 1.7°; at exact depth 0.55° -> 0.50°); None: no fit. A sphere's
            rotation is fitted the same way, about its centre (15 tuning spheres at 2 %: GD 2.59° -> 1.72°).
        consistency_px: a refinement whose tracked points reproject worse than this (pixels) and twice the tracks'
            own fit is refused (it slid where the shape does not fix it). None (default): no test.
        occlusion: ``(floor, sigmas, unknown)`` of :func:`~egotraj_builders.stages.twist.occlusion_margin`: in the
            pixels' turn and in the references of their pose fits, a point of the object is hidden where the depth
            lies in front of it by more than ``sigmas`` times the depth's roughness beside the object
            (``MotionInputs.depth_roughness``), at least ``floor``; ``unknown`` where that is not known. Until stop
            50 a fixed 3 %, which let a hand's pixels in where the depth is exact.
    """

    def __init__(self, *, motion_init: Literal["kabsch", "pnp", "joint"] = "kabsch", depth_rel_sigma: float = 0.02,
                 depth_window: int = 1, refine: bool = True, refine_voxel: float = 0.003, refine_max_dist: float = 0.01,
                 refine_lambda: float | tuple[float, float] = (0.99, 0.968), refine_max_rmse: float = 1.0,
                 refine_min_fitness: float = 0.3, window_margin_px: int = 15, glide_start: bool = False,
                 symmetric_twist: Literal["photometric", "reprojection", "tracks", "refinement"] = "photometric",
                 twist_key_deg: float = 20.0, twist_polish: Literal["auto", "pose", "twist", "none"] = "auto",
                 twist_depth_ratio: float | None = 1.35, pose_polish_ratio: float | None = 1.5,
                 consistency_px: float | None = None, refute_share: float | None = 0.05, grow_deg: float | None = 30.0,
                 occlusion: tuple[float, float, float] = (0.005, 3.0, 0.03),
                 held_turn: tuple[float, float] | None = (0.65, 0.2)):
        """Keep the parameters."""
        self.occlusion, self.held_turn = tuple(occlusion), held_turn
        self.refute_share, self.twist_depth_ratio, self.consistency_px = refute_share, twist_depth_ratio, consistency_px
        self.pose_polish_ratio, self.symmetric_twist = pose_polish_ratio, symmetric_twist
        self.twist_key_deg, self.twist_polish = twist_key_deg, twist_polish
        self.motion_init, self.depth_rel_sigma, self.depth_window = motion_init, depth_rel_sigma, depth_window
        self.refine_lambda = tuple(refine_lambda) if isinstance(refine_lambda, (tuple, list)) else (refine_lambda,) * 2
        self.refine, self.refine_voxel, self.refine_max_dist = refine, refine_voxel, refine_max_dist
        self.refine_max_rmse, self.refine_min_fitness = refine_max_rmse, refine_min_fitness
        self.window_margin_px, self.glide_start, self.grow_deg = window_margin_px, glide_start, grow_deg

    def fit(self, clip, x: MotionInputs) -> MotionFit:
        """Lift the tracks, fit every step, refine it; ``drop`` when fewer than 3 points have depth at t=0."""
        xyz, ok = lift_tracks(x.tracks, x.depth, clip.K, x.poses, self.depth_window)
        n0 = int(ok[0].sum())
        kept = (ok & ok[0]).sum(1) / max(1, n0)  # of the first frame's tracked points with depth
        if len(x.points) < 4 or n0 < 3:
            return MotionFit(None, kept, n0, drop=f"only {n0} tracked points with depth")
        source = make_cloud(x.points, x.colors, voxel=self.refine_voxel, normal_radius=3 * self.refine_max_dist)
        M, qual = self.fit_steps(clip, x, xyz, ok, source)
        fitted, refused, pins = qual["turn_fitted"], qual["turn_refused"], qual["turn_pin"]
        refuted = self.refute_share is not None and fitted.any() and refused.sum() >= self.refute_share * fitted.sum()
        held = self.held_turn is not None and fitted.any() and \
            np.mean(pins[fitted > 0] >= self.held_turn[0]) >= self.held_turn[1]  # NaN: no verdict, never held
        refuted = bool(refuted or held)
        if refuted:  # the turns the depth refused, or held, show a shape that is not a surface of revolution
            M, qual = self.fit_steps(clip, replace(x, symmetry=Symmetry("ok", np.zeros(3), float("inf"))), xyz, ok,
                                     source)
            qual.update(turn_fitted=fitted, turn_refused=refused, turn_pin=pins)  # what refuted it (the refit: none)
        support = np.where(qual["refined"] > 0, qual["refine_fitness"], 0.0) if self.refine else None  # pins t
        return MotionFit(M, kept, n0, qual, support, refuted=refuted)

    def fit_steps(self, clip, x: MotionInputs, xyz: np.ndarray, ok: np.ndarray, source) -> tuple[np.ndarray, dict]:
        """Rigid motions M(t) (T, 4, 4), each refined against the first-frame object cloud ``source``.

        Quality per step: ``refine_fitness`` / ``refine_rmse`` of the colored-ICP refinement (0 / NaN where
        none ran), ``refined`` (1 where the refinement was accepted and sets M(t); step 0 is the identity),
        ``reproj_px`` (median reprojection error of the tracked points under M(t), NaN without tracks),
        ``inconsistent`` (1 where the consistency test refused the refinement), ``turn_fitted`` (1 where the
        pixels' turn about a symmetry axis was fitted), ``turn_refused`` (1 where the depth refused it),
        ``turn_pin`` (:func:`turn_pin` of the refinement's pose, pixels; NaN where no
        pixels' turn was fitted) and ``pose_disagreement_deg`` (:func:`pose_disagreement_deg` of the refinement's
        pose and the pixels' whole fit unbounded, a flat lid's too; NaN where none ran: a sphere, a step not
        refined, the fits off, no pixel); ``turn_sd_deg`` and ``turn_sd_axis`` (T, 3): the turn that pixels and
        depth hold least at the pixels' fit (:func:`least_seen_turn`; NaN and zeros where none ran), its axis
        carried back to t = 0 by the motion kept.
        """
        T = len(xyz)
        M = np.tile(np.eye(4), (T, 1, 1))
        fit_q, rmse_q, refined = np.zeros(T), np.full(T, np.nan), np.zeros(T)
        fit_q[0], rmse_q[0], refined[0] = 1.0, 0.0, 1.0
        reproj, refused = np.full(T, np.nan), np.zeros(T)
        reproj[0], look = 0.0, _Look(occlusion=occlusion_margin(x.depth_roughness, *self.occlusion))
        model = GrowingModel.of(source, x.mask, x.depth[0], clip.K, self.refine_voxel, 3 * self.refine_max_dist,
                                self.grow_deg)  # None without a source or grow_deg
        for t in range(1, T):
            init = step_start(xyz, ok, x.tracks, M[t - 1], t, clip.K, x.poses[t], x.depth[t], self.motion_init,
                              self.depth_rel_sigma)
            if not self.refine:
                keep = ok[0] & ok[t]
                tracked = self.motion_init == "kabsch" and keep.sum() >= 3
                M[t] = robust_kabsch(xyz[0, keep], xyz[t, keep])[0] if tracked else init
                continue
            M[t], fit_q[t], rmse_q[t], target = self._refine_from(clip, x, model.cloud if model else source, init,
                                                                  M[:t], t)
            if model:
                model.grow(M[t], fit_q[t], target, clip.rgb[t], x.poses[t])
            sel = ok[0] & x.tracks.visible[t]
            err = partial(reprojection_px, X0=xyz[0], uv=x.tracks.uv[t], sel=sel, K=clip.K, pose_t=x.poses[t])
            if fit_q[t] < self.refine_min_fitness or not rmse_q[t] <= self.refine_max_rmse:  # trust only a tight fit
                M[t] = init
            elif self.consistency_px is not None and err(M[t]) > max(self.consistency_px, 2 * err(init)):
                M[t], refused[t] = init, 1.0
            else:
                refined[t] = 1.0
                M[t] = self._twist(clip, x, M[t], init, M[t - 1], xyz[0], sel, t, look, source, target)
            reproj[t] = err(M[t])  # of the motion as kept
        turns, (disagree, pins, seen), axes = np.zeros((2, T)), np.full((3, T), np.nan), np.zeros((T, 3))
        turns[0, look.turned], turns[1, look.refused] = 1.0, 1.0
        for out, steps in ((disagree, look.disagree), (pins, look.pins),
                           (seen, {k: v.sd_deg for k, v in look.seen.items()})):
            out[list(steps)] = list(steps.values())
        for k, v in look.seen.items():  # the axis on the object: where it was at t = 0
            axes[k] = M[k, :3, :3].T @ v.axis
        return M, {"refine_fitness": fit_q, "refine_rmse": rmse_q, "refined": refined, "reproj_px": reproj,
                   "inconsistent": refused, "turn_fitted": turns[0], "turn_refused": turns[1],
                   "pose_disagreement_deg": disagree, "turn_pin": pins, "turn_sd_deg": seen,
                   "turn_sd_axis": axes}

    def _twist(self, clip, x: MotionInputs, M: np.ndarray, init: np.ndarray, M_prev: np.ndarray, X0: np.ndarray,
               sel: np.ndarray, t: int, look: _Look, source=None, target: np.ndarray | None = None) -> np.ndarray:
        """A refined ``M`` with its turn about a symmetric object's axis taken as ``symmetric_twist`` says.

        ``M_prev``: the motion kept at t-1; ``look``: what the photometric turn keeps, filled on first use;
        ``source``: the first-frame object cloud; ``target``: frame t's points the refinement used.
        """
        sym = getattr(x.symmetry, "quality", "ok")
        if self.symmetric_twist == "tracks" and sym != "ok":
            return keep_twist(M, init, x.symmetry)
        if sym in ("ok", "spherical") and self.pose_polish_ratio is not None and source is not None:
            centre = x.symmetry.point if sym == "spherical" else None  # a sphere: only its rotation from the pixels
            return self._photometric_polish(clip, x, M, init, M_prev, t, look, source, target, centre=centre)
        if sym != "axis_symmetric" or self.symmetric_twist not in ("reprojection", "photometric"):
            return M
        if self.symmetric_twist == "photometric":
            if look.surface is None:  # once per clip
                look.surface = revolved_surface(x.points, x.symmetry)
                look.source = facing_normals(source, x.poses[0][:3, 3])
            if len(look.surface[0]):
                return self._photometric_twist(clip, x, M, init, M_prev, t, look, target)
        out = twist_by_reprojection(M, X0, x.tracks.uv[t], sel, clip.K, x.poses[t], x.symmetry)
        if look.source is not None and self.pose_polish_ratio is not None:  # a flat lid: the pixels' pose, only
            self._pixels_pose(clip, x, M, init, M_prev, t, look, source, target=target)  # compared with the shape's
        return out if look.source is None else self._depth_checked(out, M, look, target, x.poses[t], t)

    def _depth_checked(self, turned: np.ndarray, M: np.ndarray, look: _Look, target, pose_t, t: int) -> np.ndarray:
        """The tracks' turn ``turned`` of the refined ``M``, or ``M`` where the depth refuses the turn.

        The same test as for the pixels' turn (``twist_depth_ratio``); the step counts among the turns fitted
        and a refusal among those refused (``refute_share``). No test without frame t's points ``target``.
        """
        if self.twist_depth_ratio is None or target is None or not len(target):
            return turned
        look.turned.append(t)
        if turned is M:
            return M
        geo = self._depth_distance(look, target, pose_t)
        if geo(turned) > self.twist_depth_ratio * geo(M):
            look.refused.append(t)
            return M
        return turned

    def _photometric_twist(self, clip, x: MotionInputs, M: np.ndarray, init: np.ndarray, M_prev: np.ndarray,
                           t: int, look: _Look, target: np.ndarray) -> np.ndarray:
        """The turn of ``M`` about the axis from the pixels of the key frame, then all six from key frame and t-1.

        The first of the candidates (``twist_polish``) that the depth does not contradict, else the step as
        for an object that is not symmetric (:meth:`_photometric_polish`; ``M`` where that is off).
        """
        key, M_key = look.key if self.twist_key_deg and look.key else (t - 1, M_prev)
        grey = blurred_greys(clip.rgb, look.frames, {key, t - 1, t})
        out = twist_by_photometry(M, M_key, look.surface, (grey[key][0][0], grey[t][0][0]), clip.K,
                                  (x.poses[key], x.poses[t]), x.symmetry, (x.depth[key], x.depth[t]), look.occlusion)
        choices = [out]
        if self.twist_polish != "none":
            refs = [(M_key, grey[key][0][0], x.poses[key], x.depth[key])]
            if key != t - 1:
                refs.append((M_prev, grey[t - 1][0][0], x.poses[t - 1], x.depth[t - 1]))
            args = (refs, look.surface, tuple(a[0] for a in grey[t]), clip.K, x.poses[t], x.depth[t], look.occlusion)
            whole, free = pose_by_photometry([out, init], *args, range_from=M, unbounded=True)
            look.disagree[t] = pose_disagreement_deg(M, free, x.symmetry)
            look.seen[t] = least_seen_turn(whole, *args, shape=self._shape(look, target))
            tw = keep_twist(M, whole, x.symmetry)  # the fit's turn about the axis; the rest as the refinement has it
            choices = [whole, tw] if self.twist_polish == "pose" else [tw]
            if self.twist_polish == "auto" and photometric_cost(tw, *args) > 4.0 * photometric_cost(whole, *args):
                choices = [whole, tw]  # the pixels contradict the refinement's swing or position
        if self.twist_depth_ratio is not None:  # ... unless the depth contradicts the pixels
            geo = self._depth_distance(look, target, x.poses[t])
            at_M = geo(M)
            out = next((P for P in choices if geo(P) <= self.twist_depth_ratio * at_M), None)
            look.turned.append(t)
            look.pins[t] = turn_pin(geo, M, x.symmetry, pixel_spacing(target, x.poses[t], clip.K), base=at_M)
            if out is None:  # the depth refuses what the pixels see as a turn: not a surface of revolution here
                look.refused.append(t)
                out = M if self.pose_polish_ratio is None else \
                    self._photometric_polish(clip, x, M, init, M_prev, t, look, None, target, geo)
        else:
            out = choices[0]
        if look.key is None:
            look.key = (key, M_key)
        elif np.degrees(geodesic_angle(out[:3, :3], M_key[:3, :3])) > self.twist_key_deg:
            look.key = (t, out)  # turned far enough from the key frame: frame t is the next one
        look.frames = {k: v for k, v in {**look.frames, **grey}.items() if k in (0, look.key[0], t)}
        return out

    def _photometric_polish(self, clip, x: MotionInputs, M: np.ndarray, init: np.ndarray, M_prev: np.ndarray,
                            t: int, look: _Look, source, target: np.ndarray, geo=None,
                            centre: np.ndarray | None = None) -> np.ndarray:
        """An object that is not symmetric: ``M``, or the pixels' whole pose where they contradict ``M``.

        A sphere (``centre``: its centre, first-frame coordinates): the same with only the rotation about the
        centre fitted, the centre where ``M`` puts it (its shape shows none of the rotation, and colored ICP's
        colour term pulls that back towards frame 0's; the pixels show it, and the depth the centre), started from
        t-1's rotation too: the few tracks a hand leaves turn the tracks' start (tuning raw take 2: 12.05 -> 0.65°).

        The first frame's object points are fitted to frame t's pixels as frame 0 and frame t-1 show them
        (:func:`pose_by_photometry`, the distance along the ray kept from ``M``). The fit replaces ``M`` only
        where ``M`` costs ``pose_polish_ratio`` times as much in the pixels, and the depth does not
        contradict the fit (``twist_depth_ratio``; ``geo``: :meth:`_depth_distance` where the caller has it).
        """
        fit = self._pixels_pose(clip, x, M, init, M_prev, t, look, source, centre, target)
        if fit is None or photometric_cost(M, *fit[1]) <= self.pose_polish_ratio * photometric_cost(fit[0], *fit[1]):
            return M
        if self.twist_depth_ratio is not None:
            geo = geo or self._depth_distance(look, target, x.poses[t])
            if geo(fit[0]) > self.twist_depth_ratio * geo(M):
                return M
        return fit[0]

    def _pixels_pose(self, clip, x: MotionInputs, M: np.ndarray, init: np.ndarray, M_prev: np.ndarray, t: int,
                     look: _Look, source, centre: np.ndarray | None = None,
                     target: np.ndarray | None = None) -> tuple[np.ndarray, tuple] | None:
        """:meth:`_photometric_polish`'s fit: ``(the pixels' pose, its problem)``; None where no point faces the camera.

        Records the fit's disagreement with the refinement's ``M`` in ``look`` (not for a sphere), and its least-seen
        turn (with frame t's points ``target``, the depth's say too).
        """
        if look.source is None:
            look.source = facing_normals(source, x.poses[0][:3, 3])
        if not len(look.source[0]) or not np.any(look.source[1]):
            return None
        grey = blurred_greys(clip.rgb, look.frames, {0, t - 1, t})
        look.frames = {k: v for k, v in grey.items() if k in (0, t)}
        refs = [(np.eye(4), grey[0][0][0], x.poses[0], x.depth[0])]
        if t > 1:
            refs.append((M_prev, grey[t - 1][0][0], x.poses[t - 1], x.depth[t - 1]))
        args = (refs, look.source, tuple(a[0] for a in grey[t]), clip.K, x.poses[t], x.depth[t], look.occlusion)
        if centre is None:
            whole, free = pose_by_photometry([M, init], *args, range_from=M, unbounded=True)
            look.disagree[t] = pose_disagreement_deg(M, free, x.symmetry)
        else:  # a sphere: the centre where the refinement puts it, the rotation from the pixels
            c_t = transform_points(M, centre[None])[0]
            starts = [M, *(se3(S[:3, :3], c_t - S[:3, :3] @ centre) for S in ([init, M_prev] if t > 1 else [init]))]
            whole = pose_by_photometry(starts, *args, about=centre)
        look.seen[t] = least_seen_turn(whole, *args, shape=self._shape(look, target))
        return whole, args

    def _shape(self, look: _Look, target: np.ndarray | None) -> tuple | None:
        """:func:`least_seen_turn`'s ``shape``: the first frame's points against frame t's ``target``; None without."""
        if target is None or not len(target):
            return None
        return look.source[0], look.source[1], cKDTree(target), self.refine_max_dist

    def _depth_distance(self, look: _Look, target: np.ndarray, pose_t: np.ndarray):
        """:func:`depth_residual` of a motion, against frame t's points ``target`` seen from ``pose_t``."""
        return partial(depth_residual, points=look.source[0], normals=look.source[1], target=cKDTree(target),
                       pose=pose_t, max_dist=self.refine_max_dist)

    def _refine(self, clip, x: MotionInputs, source, M0, t: int) -> tuple[np.ndarray, float, float, np.ndarray]:
        """Step t refined from the start motion ``M0`` (:func:`~egotraj_builders.stages.refinement.refine_step`)."""
        return refine_step(source, M0, clip.K, clip.rgb[t], x.depth[t], x.poses[t],
                           None if x.dynamic is None else x.dynamic[t], max_dist=self.refine_max_dist,
                           lambda_geometric=self.refine_lambda[getattr(x.symmetry, "quality", "ok") == "spherical"],
                           margin_px=self.window_margin_px, depth_window=self.depth_window)

    def _refine_from(self, clip, x: MotionInputs, source, init: np.ndarray, kept: np.ndarray,
                     t: int) -> tuple[np.ndarray, float, float, np.ndarray]:
        """:meth:`_refine` from the tracks' start and, with ``glide_start``, from the glide (``kept``: M(0..t-1)).

        The glide's fit replaces the tracks' where it is tighter (a lower inlier RMSE) and covers as much of the
        object (a fitness no more than 0.02 lower). Not for a surface of revolution (``x.symmetry``): its shape
        cannot choose between starts that differ in its turn about the axis.
        """
        fit = self._refine(clip, x, source, init, t)
        if not self.glide_start or getattr(x.symmetry, "quality", "ok") != "ok":
            return fit
        glide = kept[-1] if t == 1 else kept[-1] @ np.linalg.inv(kept[-2]) @ kept[-1]  # at rest before step 1
        other = self._refine(clip, x, source, glide, t)
        return other if np.isfinite(other[2]) and other[1] >= fit[1] - 0.02 and not other[2] >= fit[2] else fit
