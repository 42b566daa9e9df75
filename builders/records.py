"""From a clip task and its extraction to a schema record (the dataset's sample)."""

from __future__ import annotations

import json

import numpy as np
from egotraj_builders.images import depth_png_bytes, jpeg_bytes, png_bytes

from egotraj_data import __version__
from egotraj_data.schema import validate
from egotraj_data.text import extract_verb, normalize_description


def backends_used(cfg, quality: dict) -> dict[str, str]:
    """Stage -> the backend that ran: the config's, with ``auto`` cameras resolved (``given`` or ``registration``)."""
    names = cfg.backend_names()
    if names.get("camera") == "auto" and "camera_source" in quality:
        names["camera"] = quality["camera_source"]
    return names


def make_record(task, res, cfg, *, jpeg_quality: int = 90) -> dict:
    """A validated record from ``res`` (:class:`~egotraj_builders.pipeline.Extraction`, not dropped).

    The observation (image, depth, mask, cloud) is the first frame of the localised clip; the depth is the
    depth stage's estimate of it; ``backends`` and ``params_hash`` come from the pipeline config ``cfg``.
    """
    clip = res.clip
    K = clip.K
    T = len(res.positions)
    q = res.quality
    rec = {
        "key": task.key, "source": task.source, "split": task.split, "scenario": task.scenario,
        "take_uid": task.take_uid, "start_s": float(clip.times[0]), "end_s": float(clip.times[-1]),
        "fps": float(clip.fps), "action_description": res.description,
        "action_normalized": normalize_description(res.description), "verb": extract_verb(res.description),
        "object_name": res.object_name or "", "is_rigid": bool(res.is_rigid),
        "fx": float(K[0, 0]), "fy": float(K[1, 1]), "cx": float(K[0, 2]), "cy": float(K[1, 2]),
        "width": int(clip.rgb.shape[2]), "height": int(clip.rgb.shape[1]),
        "image": jpeg_bytes(clip.rgb[0], jpeg_quality), "depth": depth_png_bytes(res.depth0),
        "mask": png_bytes(res.mask.astype(np.uint8) * 255), "points": res.points.astype(np.float32),
        "positions": np.asarray(res.positions, np.float32), "rotvecs": np.asarray(res.rotvecs, np.float32),
        "quaternions": np.asarray(res.quaternions, np.float32), "init_bbox": np.asarray(res.init_bbox, np.float32),
        "camera_poses": np.asarray(res.camera_poses, np.float32),
        "frame_indices": np.asarray(clip.frames, np.int32),
        "reg_fitness": np.asarray(q.get("reg_fitness", np.ones(T)), np.float32),
        "reg_rmse": np.nan_to_num(np.asarray(q.get("reg_rmse", np.zeros(T)), np.float32)),
        "track_kept": np.asarray(q.get("track_kept", np.ones(T)), np.float32),
        "seg_score": float(res.seg_score), "pipeline_version": __version__,
        "quality": res.symmetry.quality if res.symmetry is not None else "ok",
        "symmetry_axis": np.asarray(res.symmetry.axis if res.symmetry is not None else np.zeros(3), np.float32),
        "turn_sd_deg": np.asarray(q.get("turn_sd_deg", np.full(T, np.nan)), np.float32),
        "turn_sd_axis": np.asarray(q.get("turn_sd_axis", np.zeros((T, 3))), np.float32),
        "backends": json.dumps(backends_used(cfg, q), sort_keys=True), "params_hash": cfg.params_hash(),
    }
    validate(rec, where=task.key)
    return rec
