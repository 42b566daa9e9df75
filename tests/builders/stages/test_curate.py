"""Curation rules (``stages/curate.py``): every check drops with its stage and reason."""

from __future__ import annotations

import numpy as np
from egotraj_builders.config import CurationConfig
from egotraj_builders.stages.curate import check, out_of_frame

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
