"""RGB-D registration (``stages/registration.py``) against a known camera motion."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("open3d", reason="install egotraj[build]")

from egotraj_builders.stages.registration import PRESETS, register_sequence
from egotraj_builders.synthetic.render import Renderer
from egotraj_builders.synthetic.world import TakeConfig, sample_take

from egotraj_data import geometry as G


def test_registration_recovers_a_known_camera_motion():
    take = sample_take(3, replace(TakeConfig(width=224, height=224), head_rot_deg=0.0, head_trans_cm=0.0))
    T_move = G.se3(G.rpy_to_matrix(np.radians([1.0, -1.5, 0.8])), np.array([0.015, -0.01, 0.02]))
    cams = np.stack([take.camera[0], take.camera[0] @ T_move])
    items = [(b, take.poses[b.name][0]) for b in take.bodies]
    r = Renderer(take.K, 224, 224, ss=2)
    frames = [r.render(items, c) for c in cams]
    rgb = np.stack([f.rgb for f in frames])
    depth = np.stack([np.where(f.depth > 0, f.depth, np.nan) for f in frames])
    poses, fit, rmse = register_sequence(rgb, depth, take.K, None, PRESETS["egotraj"])
    assert np.linalg.norm(poses[1][:3, 3] - T_move[:3, 3]) < 0.002
    assert np.degrees(G.geodesic_angle(poses[1][:3, :3], T_move[:3, :3])) < 0.1
    assert fit[1] > 0.8 and rmse[1] < 0.01
    np.testing.assert_array_equal(poses[0], np.eye(4))
