"""The held-out families: another depth-error model and another scene family, tuning bytes unchanged."""

import numpy as np
import pytest

pytest.importorskip("open3d")

from egotraj_builders.synthetic.heldout import RISER_ID, SYMMETRIC
from egotraj_builders.synthetic.noise import MonocularDepthNoise
from egotraj_builders.synthetic.world import TakeConfig, sample_take

SMALL = TakeConfig(width=64, height=64, actions=1, supersample=1, towel_prob=0.0)


def test_heldout_noise_family_differs_and_keeps_its_level():
    depth = np.full((96, 96), 1.0, np.float32)
    tune = MonocularDepthNoise(0.02, depth.shape, seed=3).apply(depth, 0)
    held = MonocularDepthNoise(0.02, depth.shape, seed=3, family="heldout").apply(depth, 0)
    assert not np.array_equal(tune, held)
    ok = held > 0
    rel = held[ok] / depth[ok] - 1
    assert 0.005 < rel.std() < 0.08  # a 2 % model, not another scale
    assert 0.002 < (held == 0).mean() < 0.05  # holes at its own rate
    with pytest.raises(ValueError, match="unknown depth noise family 'other'"):
        MonocularDepthNoise(0.02, depth.shape, seed=3, family="other")


def test_heldout_noise_grows_with_depth():
    near, far = np.full((64, 64), 0.5, np.float32), np.full((64, 64), 1.5, np.float32)
    n = MonocularDepthNoise(0.05, near.shape, seed=0, family="heldout")
    f_near, f_far = n.apply(near, 0) / near, n.apply(far, 0) / far
    assert np.median(f_far[f_far > 0]) - np.median(f_near[f_near > 0]) > 0.05  # 1.5 x 5 % per metre


def test_heldout_scenes_tilt_lift_and_favour_symmetric_objects():
    takes = [sample_take(s, TakeConfig(**{**SMALL.__dict__, "scene": "heldout"})) for s in range(1000, 1016)]
    tilts = []
    for t in takes:
        z = t.poses["table"][0, :3, 2]
        tilts.append(np.degrees(np.arccos(z[2])))
    assert 3 - 1e-6 <= min(tilts) and max(tilts) <= 10 + 1e-6
    assert sum(any(b.instance_id == RISER_ID for b in t.bodies) for t in takes) >= 2
    cats = [t.body(t.actions[0].body).meta.get("category") for t in takes]
    assert sum(c in SYMMETRIC for c in cats) >= 4
    # the tuning family is untouched: its tables stay level, and no scene draws from the other's stream
    flat = sample_take(1000, SMALL)
    np.testing.assert_allclose(flat.poses["table"][0], np.eye(4))
    with pytest.raises(ValueError, match="scene must be one of"):
        sample_take(0, TakeConfig(scene="kitchen"))


def test_riser_lifts_the_object_off_the_table():
    for s in range(1000, 1040):
        t = sample_take(s, TakeConfig(**{**SMALL.__dict__, "scene": "heldout"}))
        if any(b.instance_id == RISER_ID for b in t.bodies):
            break
    else:
        pytest.fail("no riser in 40 held-out takes")
    obj = t.poses[t.actions[0].body][0]
    table = t.poses["table"][0]
    height = (np.linalg.inv(table) @ obj)[2, 3]  # the object's base in the table's frame
    assert 0.04 - 1e-6 <= height <= 0.12 + 1e-6


@pytest.mark.parametrize("family", ["tuning", "heldout"])
def test_noise_tilt_is_the_slope_of_a_flat_surface_it_bends(family):
    K = np.array([[300.0, 0, 95.5], [0, 300.0, 95.5], [0, 0, 1]])
    depth = np.full((192, 192), 0.6, np.float32)  # a wall facing the camera
    mask = np.zeros(depth.shape, bool)
    mask[40:150, 50:160] = True
    n = MonocularDepthNoise(0.05, depth.shape, seed=7, family=family)
    z = n.apply(depth, 12)
    v, u = np.nonzero(mask & (z > 0))
    x, y = (u - K[0, 2]) * z[v, u] / K[0, 0], (v - K[1, 2]) * z[v, u] / K[1, 1]
    slope = np.linalg.lstsq(np.stack([np.ones_like(x), x, y], 1), z[v, u], rcond=None)[0][1:]
    tilt = n.tilt(12, mask, K)
    assert np.linalg.norm(tilt) > 0.02  # a 5 % field bends a wall visibly over 110 pixels
    np.testing.assert_allclose(tilt, slope, atol=0.1 * np.linalg.norm(tilt))
    assert not MonocularDepthNoise(0.0, depth.shape, seed=7).tilt(12, mask, K).any()
    assert not n.tilt(12, np.zeros_like(mask), K).any()
