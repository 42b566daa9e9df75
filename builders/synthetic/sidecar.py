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
from egotraj_builders.clip import Truth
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
    """Write frame ``index``'s depth (uint16 mm PNG) and instance ids (uint8 PNG)."""
    write_bytes(root / "depth" / f"{index:06d}.png", depth_png_bytes(frame.depth))
    write_bytes(root / "instances" / f"{index:06d}.png", png_bytes(frame.instance))


class Sidecar:
    """Reader of one ``ground_truth/<name>/`` folder: poses, depth, instance maps, actions."""

    def __init__(self, root: str | Path):
        """Read ``gt.json`` and ``poses.npz`` of ``root``."""
        import json

        self.root = Path(root)
        self.gt = json.loads((self.root / "gt.json").read_text())
        with np.load(self.root / "poses.npz", allow_pickle=False) as z:
            self.camera, self.objects = z["camera"], z["objects"]
        self.instances = {r["name"]: r for r in self.gt["instances"]}

    def depth(self, frames) -> np.ndarray:
        """(T, H, W) float32 metres of video frames ``frames``, NaN where nothing was hit."""
        from egotraj_builders.clip_dir import read_depth_file

        return np.stack([read_depth_file(self.root / "depth" / f"{i:06d}.png") for i in frames])

    def instance_maps(self, frames) -> np.ndarray:
        """(T, H, W) uint8 instance ids of video frames ``frames``."""
        import cv2

        return np.stack([cv2.imread(str(self.root / "instances" / f"{i:06d}.png"), cv2.IMREAD_UNCHANGED)
                         for i in frames])

    def action_near(self, timestamp: float) -> dict:
        """The generated action whose timestamp is closest to ``timestamp`` (seconds)."""
        return min(self.gt["actions"], key=lambda a: abs(a["timestamp"] - timestamp))

    def truth(self, frames, action: dict) -> Truth:
        """The :class:`~egotraj_builders.clip.Truth` of video frames ``frames`` for ``action``."""
        hand = self.instances.get("hand", {}).get("instance_id")
        return Truth(depth=self.depth(frames), instances=self.instance_maps(frames),
                     object_instance=self.instances[action["body"]]["instance_id"], hand_instance=hand,
                     span=(action["start_s"], action["end_s"]), text=action["text"])
