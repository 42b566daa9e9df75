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


def two_frames():
    """Two rendered RGB-D frames of a still scene, the camera moved by a known ``T_move`` between them."""
    take = sample_take(3, replace(TakeConfig(width=224, height=224), head_rot_deg=0.0, head_trans_cm=0.0))
    T_move = G.se3(G.rpy_to_matrix(np.radians([1.0, -1.5, 0.8])), np.array([0.015, -0.01, 0.02]))
    cams = np.stack([take.camera[0], take.camera[0] @ T_move])
    items = [(b, take.poses[b.name][0]) for b in take.bodies]
    r = Renderer(take.K, 224, 224, ss=2)
    frames = [r.render(items, c) for c in cams]
    rgb = np.stack([f.rgb for f in frames])
    depth = np.stack([np.where(f.depth > 0, f.depth, np.nan) for f in frames])
    return take, cams, T_move, rgb, depth


def test_registration_recovers_a_known_camera_motion():
    take, _, T_move, rgb, depth = two_frames()
    poses, fit, rmse = register_sequence(rgb, depth, take.K, None, PRESETS["egotraj"])
    assert np.linalg.norm(poses[1][:3, 3] - T_move[:3, 3]) < 0.002
    assert np.degrees(G.geodesic_angle(poses[1][:3, :3], T_move[:3, :3])) < 0.1
    assert fit[1] > 0.8 and rmse[1] < 0.01
    np.testing.assert_array_equal(poses[0], np.eye(4))


def test_the_default_camera_takes_the_clips_poses_where_it_has_them_and_registers_where_not():
    from egotraj_builders.clip import Clip
    from egotraj_builders.config import load_config
    from egotraj_builders.registry import CAMERA

    take, cams, T_move, rgb, depth = two_frames()
    stage = load_config().camera
    assert stage.backend == "auto"
    auto = CAMERA.create(stage.backend, stage.params)
    wrong = cams @ G.se3(np.eye(3), np.array([0.0, 0.05, 0.0]))  # poses the images do not show: taken as given
    given = auto.estimate(Clip(rgb, take.K, np.arange(2) / 20, np.arange(2), 20.0, T_world_camera=wrong), depth)
    assert given.source == "given" and given.metric
    np.testing.assert_allclose(given.poses, np.linalg.inv(wrong[0]) @ wrong, atol=1e-12)
    reg = auto.estimate(Clip(rgb, take.K, np.arange(2) / 20, np.arange(2), 20.0), depth)
    assert reg.source == "registration" and not reg.metric
    assert np.linalg.norm(reg.poses[1][:3, 3] - T_move[:3, 3]) < 0.002
    paper = load_config("paper").camera  # the paper's and the release's presets reproduce their registration
    assert paper.backend == "registration"
