"""Shared fixtures: factories for trajectories and full schema records."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation


def make_record(T: int = 20, N: int = 64, seed: int = 0, **overrides) -> dict:
    """A schema-valid record with a smooth random trajectory (first-frame camera coordinates)."""
    rng = np.random.default_rng(seed)
    steps = np.linspace(0, 1, T)[:, None]
    positions = np.array([0.05, -0.02, 0.6]) + steps * rng.normal(0, 0.1, 3)
    rotvecs = steps * rng.normal(0, 0.5, 3)
    quats = Rotation.from_rotvec(rotvecs).as_quat(canonical=True)
    cam = np.tile(np.eye(4), (T, 1, 1))
    cam[:, :3, 3] = steps * [0.01, 0.0, 0.005]
    rec = {
        "key": f"synthetic_take{seed:03d}_000000", "source": "synthetic", "split": "train",
        "scenario": "Cooking", "take_uid": f"take{seed:03d}", "start_s": 1.0, "end_s": 1.0 + (T - 1) / 20,
        "fps": 20.0, "action_description": "C picks up the mug from the table.",
        "action_normalized": "picks up the mug from the table", "verb": "pick up", "object_name": "mug",
        "is_rigid": True, "fx": 300.0, "fy": 300.0, "cx": 223.5, "cy": 223.5, "width": 448, "height": 448,
        "image": b"\xff\xd8fakejpeg", "depth": np.full((4, 4), 600, np.uint16), "mask": np.ones((4, 4), np.uint8),
        "points": rng.normal(0, 0.02, (N, 6)).astype(np.float32),
        "positions": positions.astype(np.float32), "rotvecs": rotvecs.astype(np.float32),
        "quaternions": quats.astype(np.float32), "init_bbox": rng.normal(0, 0.05, (8, 3)).astype(np.float32),
        "camera_poses": cam.astype(np.float32), "reg_fitness": np.ones(T, np.float32),
        "reg_rmse": np.zeros(T, np.float32), "track_kept": np.ones(T, np.float32), "seg_score": 0.9,
        "pipeline_version": "0.1.0", "backends": '{"depth": "oracle"}', "params_hash": "0123456789abcdef",
    }
    rec.update(overrides)
    return rec


@pytest.fixture
def record_factory():
    return make_record


@pytest.fixture
def rng():
    return np.random.default_rng(1234)
