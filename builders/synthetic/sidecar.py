"""The ``ground_truth/`` sidecar that the real datasets do not have: per-frame poses, depth and instances.

Only the oracle backends (depth, segmentation) and the accuracy benchmarks read it. Layout, per take
or clip ``ground_truth/<name>/``: ``gt.json`` (instances, actions, intrinsics, frame count),
``poses.npz`` (``camera`` (F, 4, 4) T_world_camera, ``objects`` (F, B, 4, 4) T_world_body in the
order of ``gt.json['instances']``, ``towel_fold`` (F,)), ``depth/%06d.png`` (uint16 mm, sensor
orientation) and ``instances/%06d.png`` (uint8 instance ids).
"""

from __future__ import annotations

import io
from dataclasses import asdict
from pathlib import Path

import numpy as np
from egotraj_builders.images import depth_png_bytes, png_bytes
from egotraj_builders.synthetic.io import write_bytes, write_json
from egotraj_builders.synthetic.render import Frame
from egotraj_builders.synthetic.world import Take

SIDECAR_VERSION = 1


def write_take_truth(root: Path, take: Take, extra: dict | None = None) -> None:
    """Write ``gt.json`` and ``poses.npz`` for a take (frames are written by :func:`write_frame_truth`)."""
    c = take.config
    K = take.K
    gt = {
        "version": SIDECAR_VERSION, "seed": take.seed, "fps": c.fps, "n_frames": take.n_frames,
        "width": c.width, "height": c.height, "image_orientation": "sensor",
        "intrinsics": {"fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2]},
        "instances": take.instance_table(), "actions": [asdict(a) for a in take.actions],
        "depth_scale_mm": 1000.0, **(extra or {}),
    }
    write_json(root / "gt.json", gt)
    buf = io.BytesIO()
    objects = np.stack([take.poses[b.name] for b in take.bodies], axis=1)
    fold = take.towel_fold if take.towel_fold is not None else np.zeros(take.n_frames)
    np.savez_compressed(buf, camera=take.camera, objects=objects, towel_fold=fold)
    write_bytes(root / "poses.npz", buf.getvalue())


def write_frame_truth(root: Path, index: int, frame: Frame) -> None:
    write_bytes(root / "depth" / f"{index:06d}.png", depth_png_bytes(frame.depth))
    write_bytes(root / "instances" / f"{index:06d}.png", png_bytes(frame.instance))
