"""From a clip and its extraction to a schema record (the dataset's sample)."""

from __future__ import annotations

import json

import numpy as np
from egotraj_builders.images import depth_png_bytes, jpeg_bytes, png_bytes

from egotraj_data import __version__
from egotraj_data.schema import validate
from egotraj_data.text import extract_verb, normalize_description


def make_record(task, clip, traj: dict, *, depth0: np.ndarray, mask: np.ndarray, points: np.ndarray,
                init_bbox: np.ndarray, quality: dict, seg_score: float, object_name: str, is_rigid: bool,
                text: str, backends: dict, params_hash: str, split: str, jpeg_quality: int = 90) -> dict:
    """A validated record; ``traj`` has positions, rotvecs, quaternions, camera_poses (first-frame camera)."""
    K = clip.K
    times = clip.extras.get("times")
    start = float(times[0]) if times is not None else task.start_s
    end = float(times[-1]) if times is not None else task.end_s
    T = len(traj["positions"])
    rec = {
        "key": task.key, "source": task.source, "split": split, "scenario": task.scenario,
        "take_uid": task.take_uid, "start_s": start, "end_s": end, "fps": float(clip.meta.get("fps", 20.0)),
        "action_description": text, "action_normalized": normalize_description(text), "verb": extract_verb(text),
        "object_name": object_name or "", "is_rigid": bool(is_rigid),
        "fx": float(K[0, 0]), "fy": float(K[1, 1]), "cx": float(K[0, 2]), "cy": float(K[1, 2]),
        "width": int(clip.rgb.shape[2]), "height": int(clip.rgb.shape[1]),
        "image": jpeg_bytes(clip.rgb[0], jpeg_quality), "depth": depth_png_bytes(depth0),
        "mask": png_bytes(mask.astype(np.uint8) * 255), "points": points.astype(np.float32),
        "positions": np.asarray(traj["positions"], np.float32), "rotvecs": np.asarray(traj["rotvecs"], np.float32),
        "quaternions": np.asarray(traj["quaternions"], np.float32), "init_bbox": np.asarray(init_bbox, np.float32),
        "camera_poses": np.asarray(traj["camera_poses"], np.float32),
        "frame_indices": np.asarray(clip.frames if clip.frames is not None else np.arange(T), np.int32),
        "reg_fitness": np.asarray(quality.get("reg_fitness", np.ones(T)), np.float32),
        "reg_rmse": np.nan_to_num(np.asarray(quality.get("reg_rmse", np.zeros(T)), np.float32)),
        "track_kept": np.asarray(quality.get("track_kept", np.ones(T)), np.float32),
        "seg_score": float(seg_score), "pipeline_version": __version__,
        "backends": json.dumps(backends, sort_keys=True), "params_hash": params_hash,
    }
    validate(rec, where=task.key)
    return rec
