"""Curation rules (``stages/curate.py``): every check drops with its stage and reason."""

from __future__ import annotations

import numpy as np
from egotraj_builders.config import CurationConfig
from egotraj_builders.stages.curate import check, in_view, out_of_frame, plane_share

from egotraj_data.geometry import rotvec_to_matrix, se3

CFG = CurationConfig()
MASK = np.pad(np.ones((4, 4), bool), 4)


def common(**kw):
    base = dict(is_rigid=True, seg_score=0.9, mask=MASK, track_kept=np.ones(4), n_points=200,
                reg_fitness=np.ones(4), cfg=CFG)
    return {**base, **kw}


def test_out_of_frame():
    m = np.zeros((10, 10), bool)
    m[0, 3] = True
    assert out_of_frame(m) and not out_of_frame(MASK)


def test_each_check_names_its_stage():
    assert check(**common()) is None
    assert check(**common(is_rigid=False)).stage == "rigidity"
    assert check(**common(seg_score=0.1)).reason == "segmentation confidence 0.10 < 0.3"
    edge = MASK.copy()
    edge[0, 5] = True
    assert check(**common(mask=edge)).stage == "segment"
    assert check(**common(mask=edge, cfg=CurationConfig(drop_out_of_frame=False))) is None
    assert check(**common(n_points=5)).reason == "only 5 tracked points with depth (< 12)"
    drop = check(**common(reg_fitness=np.array([1.0, 0.9, 0.1, 0.9])))
    assert drop.stage == "camera" and "step 2" in drop.reason


def test_a_step_with_lost_tracks_is_kept_only_where_the_refinement_pins_it():
    kept = np.array([1.0, 0.8, 0.1, 0.05])  # the tracks are lost from step 2 (a lid flipped open)
    assert check(**common(track_kept=kept)) is not None  # tracks alone: dropped
    assert check(**common(track_kept=kept, refine_fitness=np.array([1.0, 0.9, 0.8, 0.7]))) is None
    drop = check(**common(track_kept=kept, refine_fitness=np.array([1.0, 0.9, 0.8, 0.2])))
    assert drop.stage == "track" and "step 3" in drop.reason and "fitness 0.20" in drop.reason


def test_a_refinement_does_not_pin_a_step_where_the_object_leaves_the_image():
    """A sphere handed over out of the image: every track lost, the refinement tight on another surface."""
    tight = np.array([1.0, 0.99, 0.97, 0.96])
    gone = np.array([1.0, 0.3, 0.01, 0.0])
    view = np.array([1.0, 1.0, 0.85, 1.0])
    drop = check(**common(track_kept=gone, refine_fitness=tight, view=view))
    assert drop.stage == "track" and "step 2" in drop.reason
    assert "85% of the object lies inside the image" in drop.reason
    assert check(**common(track_kept=gone, refine_fitness=tight, view=np.ones(4))) is None  # a flip in view
    assert check(**common(track_kept=np.ones(4), refine_fitness=tight, view=view)) is None  # tracked at the border
    off = CurationConfig(min_in_view=None)
    assert check(**common(track_kept=gone, refine_fitness=tight, view=view, cfg=off)) is None


def test_the_share_of_the_object_in_view_follows_the_motion_and_the_camera():
    K = np.array([[100.0, 0, 50], [0, 100, 50], [0, 0, 1]])
    pts = np.random.default_rng(0).uniform([-0.02, -0.02, 0.48], [0.02, 0.02, 0.52], (200, 3))  # at the centre
    still, moved, turned = np.eye(4), se3(np.eye(3), np.array([0.25, 0.0, 0.0])), np.eye(4)
    turned[:3, :3] = rotvec_to_matrix(np.array([0.0, np.radians(26.6), 0.0]))  # the head turned to follow it
    share = in_view(pts, np.stack([still, moved, moved]), np.stack([still, still, turned]), K, (100, 100))
    assert share[0] == 1.0 and share[1] < 0.6 and share[2] == 1.0, share
    behind = se3(np.eye(3), np.array([0.0, 0.0, -1.0]))
    assert in_view(pts, behind[None], still[None], K, (100, 100))[0] == 0.0


def _on_table(z_top: float, n: int = 400, seed: int = 0) -> np.ndarray:
    """Points of a 16 x 3 cm slab on the table z = 0 (z up), from 0 to ``z_top`` metres high."""
    rng = np.random.default_rng(seed)
    return rng.uniform([-0.08, -0.015, 0.0], [0.08, 0.015, z_top], (n, 3))


def test_the_share_of_the_object_on_its_support_plane_follows_the_motion():
    plane = (np.array([0.0, 0.0, 1.0]), 0.0)
    flat, tall = _on_table(0.012), _on_table(0.10)  # a spoon lying on the table; a box standing on it
    still = np.tile(np.eye(4), (3, 1, 1))
    assert plane_share(flat, still, plane, 0.01)[0] > 0.8 and plane_share(tall, still, plane, 0.01)[0] < 0.15
    lifted = still.copy()
    lifted[1, 2, 3] = 0.05  # the spoon lifted 5 cm at step 1
    lifted[2] = se3(rotvec_to_matrix(np.array([0.0, np.pi / 2, 0.0])), np.zeros(3))  # stood on end at step 2
    share = plane_share(flat, lifted, plane, 0.01)
    assert share[1] == 0 and share[2] < 0.2, share
    assert np.array_equal(plane_share(flat, still, (-plane[0], 0.0), 0.01), plane_share(flat, still, plane, 0.01))


def test_a_refinement_does_not_pin_a_step_where_the_object_lies_on_the_table():
    """A spoon pushed about flat on the table: the table's points fit its surface in many poses (seed 1094)."""
    kept = np.array([1.0, 0.8, 0.1, 0.05])
    tight = np.array([1.0, 0.99, 1.0, 0.98])
    share = np.array([0.4, 0.45, 0.66, 0.9])
    drop = check(**common(track_kept=kept, refine_fitness=tight, plane_share=share))
    assert drop.stage == "track" and "step 2" in drop.reason and "66% of its points within 1 cm" in drop.reason
    assert check(**common(track_kept=kept, refine_fitness=tight, plane_share=np.full(4, 0.1))) is None  # standing
    assert check(**common(track_kept=np.ones(4), refine_fitness=tight, plane_share=share)) is None  # tracked
    assert check(**common(track_kept=kept, refine_fitness=tight, plane_share=share,
                          cfg=CurationConfig(max_plane_share=None))) is None


def test_a_clip_whose_shape_and_pixels_disagree_on_the_pose_is_dropped():
    nan = float("nan")
    drop = check(**common(pose_disagreement=np.array([nan, 3.5, 3.0, 1.0])))  # median of the measured: 3.0
    assert drop.stage == "motion" and "3.00 deg (median over 3 steps; > 2.8)" in drop.reason
    assert check(**common(pose_disagreement=np.array([nan, 1.0, 2.0, 3.5]))) is None
    assert check(**common(pose_disagreement=np.full(4, nan))) is None  # never measured (a sphere)
    off = CurationConfig(max_pose_disagreement_deg=None)
    assert check(**common(pose_disagreement=np.full(4, 9.0), cfg=off)) is None


def test_a_refinement_does_not_pin_a_step_where_the_pixels_contradict_it():
    """A cylinder flipped over, its tracks lost: the refinement holds a wrong part of its side at fitness 0.6-0.85
    while the pixels' fit puts it 15-21° away (held-out 1607 at 1 %, 23° off); the median over the clip is 2.4°."""
    nan = float("nan")
    kept = np.array([1.0, 0.6, 0.1, 0.05, 0.0, 0.0, 0.0, 0.0])
    tight = np.array([1.0, 0.9, 0.8, 0.7, 0.65, 0.7, 0.6, 0.7])
    dis = np.array([nan, 12.0, 1.0, 1.0, 1.0, 2.4, 20.8, 14.9])  # step 1 is tracked: the tracks pin it
    run = dict(track_kept=kept, refine_fitness=tight, reg_fitness=np.ones(8))
    drop = check(**common(**run, pose_disagreement=dis))
    assert drop.stage == "track" and "at step 6" in drop.reason and "20.8 deg off the refinement's pose" in drop.reason
    assert "more than 10.0 deg at 2 steps without tracks" in drop.reason
    assert check(**common(**run, pose_disagreement=np.r_[dis[:7], 1.0])) is None  # one such step: no verdict
    assert check(**common(**run, pose_disagreement=np.r_[dis[:7], nan])) is None  # unmeasured
    assert check(**common(**{**run, "track_kept": np.ones(8)}, pose_disagreement=dis)) is None  # tracked there
    off = CurationConfig(step_disagreement=None)
    assert check(**common(**run, pose_disagreement=dis, cfg=off)) is None


def test_a_clip_whose_steps_without_tracks_the_pixels_contradict_is_dropped():
    """A bowl handed over, its tracks lost at its last steps: the pixels' fit is 3-8° off the refinement's pose there,
    under the 10° of ``step_disagreement``, and the tracked steps agree (raw diagnosis take 1295, 13-15° off)."""
    nan = float("nan")
    kept = np.r_[np.ones(6), np.full(4, 0.1)]
    dis = np.r_[nan, np.full(5, 0.5), 8.0, 3.9, 4.2, 3.0]  # the median of the clip: 0.5; of the lost steps: 4.05
    run = dict(track_kept=kept, refine_fitness=np.full(10, 0.8), reg_fitness=np.ones(10))
    drop = check(**common(**run, pose_disagreement=dis))
    assert drop.stage == "motion" and "where the tracks are lost" in drop.reason
    assert "by 4.05 deg (median over 4 steps; > 3.5)" in drop.reason
    assert check(**common(**run, pose_disagreement=np.r_[dis[:6], 8.0, 3.0, 3.2, 3.0])) is None  # median 3.1
    assert check(**common(**run, pose_disagreement=np.r_[dis[:6], 8.0, nan, nan, nan])) is None  # one measured
    assert check(**common(**{**run, "track_kept": np.ones(10)}, pose_disagreement=dis)) is None  # tracked there
    assert check(**common(**run, pose_disagreement=dis, cfg=CurationConfig(lost_disagreement_deg=None))) is None


def test_a_clip_whose_refinement_pins_too_few_steps_is_dropped():
    """The tracks survive but the refinement is refused at most steps: the motion rests on the 2D tracks alone."""
    few = np.array([1.0, 0.9, 0.0, 0.0])  # step 0 does not count: 1 of 3 steps pinned
    drop = check(**common(refine_fitness=few))
    assert drop.stage == "motion" and "only 33% of the steps (< 50%)" in drop.reason
    assert check(**common(refine_fitness=np.array([1.0, 0.9, 0.6, 0.0]))) is None  # 2 of 3
    assert check(**common(refine_fitness=np.array([1.0, 0.9, 0.4, 0.4]))) is not None  # accepted, but not tight
    assert check(**common(refine_fitness=None)) is None  # no refinement ran (given poses)
    assert check(**common(refine_fitness=few, cfg=CurationConfig(min_pinned_share=None))) is None


def test_a_clip_whose_object_has_too_little_depth_inside_its_outline_is_dropped():
    from egotraj_builders.stages.clouds import inner_pixels

    v, u = np.mgrid[0:64, 0:64]
    depth = np.full((64, 64), 0.6, np.float32)
    thin = (np.abs(u - 32) <= 2) & (v >= 10) & (v < 50)  # a 5-pixel-wide handle: only its middle column is inside
    assert len(inner_pixels(depth, thin)[0]) == 36  # 2 px in from each end too
    wide = (np.abs(u - 32) <= 8) & (v >= 10) & (v < 50)
    assert len(inner_pixels(depth, wide)[0]) == 13 * 36  # 2 px in from every side
    assert len(inner_pixels(np.where(wide, np.nan, depth), wide)[0]) == 0  # no depth: nothing counted
    on = CurationConfig()
    assert on.min_inner_pixels == 100  # on by default
    drop = check(**common(inner_pixels=36, cfg=on))
    assert drop.stage == "depth" and drop.reason.startswith("only 36 of the object's pixels with depth (counted as")
    assert check(**common(inner_pixels=13 * 36, cfg=on)) is None
    assert check(**common(inner_pixels=None, cfg=on)) is None  # not counted
    assert check(**common(inner_pixels=36, cfg=CurationConfig(min_inner_pixels=None))) is None  # turned off


def test_the_inner_pixel_count_means_the_same_at_any_resolution():
    """The same view at 448² and at 224²: the outline's 2 px become 1, and each pixel counts 4."""
    import cv2
    from egotraj_builders.stages.clouds import inner_pixels, inner_pixels_at

    v, u = np.mgrid[0:448, 0:448]
    mask = ((u - 224) ** 2 / 40 ** 2 + (v - 200) ** 2 / 12 ** 2) <= 1  # a thin, distant object seen edge on
    depth = np.full(mask.shape, 0.8, np.float32)
    full = inner_pixels_at(depth, mask)
    assert full == len(inner_pixels(depth, mask)[0])  # at 448² the count is the frame's own
    half = cv2.resize(mask.astype(np.uint8), (224, 224), interpolation=cv2.INTER_AREA) >= 0.5
    small = inner_pixels_at(depth[::2, ::2], half)
    assert abs(small / full - 1) < 0.15, (small, full)
    assert len(inner_pixels(depth[::2, ::2], half)[0]) < 0.3 * full  # the frame's own count: 4x and more fewer
