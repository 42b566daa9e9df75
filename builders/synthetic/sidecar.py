"""The ``ground_truth/`` sidecar that the real datasets do not have: per-frame poses, depth and instances.

Only the oracle backends (depth, segmentation, localisation, description) and the accuracy benchmarks read
it, never the readers. Layout, per take or clip ``ground_truth/<name>/``: ``gt.json`` (instances, actions,
frame count, ``raw_camera``: the model of the raw images), ``poses.npz`` (``camera`` (F, 4, 4) the upright
camera ``T_world_camera`` the readers' frames are seen from, ``sensor`` (F, 4, 4) the raw images' camera,
``objects`` (F, B, 4, 4) ``T_world_body`` in the order of ``gt.json['instances']``, ``towel_fold`` (F,)),
``depth/%06d.png`` (uint16 mm) and ``instances/%06d.png`` (uint8 ids), both in the raw images' pixels. Truth
for a clip is mapped into its frames with the reader's own rectifier (:meth:`Sidecar.truth`).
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


def write_take_truth(root: Path, take: Take, extra: dict | None = None, *, sensor: np.ndarray | None = None) -> None:
    """Write ``gt.json`` and ``poses.npz`` for a take (frames are written by :func:`write_frame_truth`).

    ``sensor``: the raw images' camera poses when they differ from ``take.camera`` (the sideways fisheye).
    """
    c = take.config
    gt = {
        "version": SIDECAR_VERSION, "seed": take.seed, "fps": c.fps, "n_frames": take.n_frames,
        "width": c.width, "height": c.height, "instances": take.instance_table(),
        "actions": [asdict(a) for a in take.actions], "depth_scale_mm": 1000.0, **(extra or {}),
    }
    write_json(root / "gt.json", gt)
    buf = io.BytesIO()
    objects = np.stack([take.poses[b.name] for b in take.bodies], axis=1)
    fold = take.towel_fold if take.towel_fold is not None else np.zeros(take.n_frames)
    np.savez_compressed(buf, camera=take.camera, sensor=take.camera if sensor is None else sensor, objects=objects,
                        towel_fold=fold)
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

    def depth(self, frames, rectify=None) -> np.ndarray:
        """Ground-truth depth of video frames.

        (T, H, W) float32 metres of video frames ``frames``, NaN where nothing was hit, in the raw images'
        pixels or, with ``rectify`` (the reader's :class:`~egotraj_builders.readers.aria.Rectifier` of raw images
        to a clip's), in the clip's (:meth:`~egotraj_builders.readers.aria.Rectifier.depth`).
        """
        from egotraj_builders.clip_dir import read_depth_file

        maps = [read_depth_file(self.root / "depth" / f"{i:06d}.png") for i in frames]
        return np.stack([rectify.depth(m) if rectify else m for m in maps])

    def instance_maps(self, frames, rectify=None) -> np.ndarray:
        """(T, H, W) uint8 instance ids of video frames ``frames`` (raw pixels, or the clip's with ``rectify``)."""
        import cv2

        maps = [cv2.imread(str(self.root / "instances" / f"{i:06d}.png"), cv2.IMREAD_UNCHANGED) for i in frames]
        return np.stack([rectify.mask(m) if rectify else m for m in maps])

    def action_near(self, timestamp: float) -> dict:
        """The generated action whose timestamp is closest to ``timestamp`` (seconds)."""
        return min(self.gt["actions"], key=lambda a: abs(a["timestamp"] - timestamp))

    def truth(self, frames, action: dict, rectify=None) -> Truth:
        """The :class:`~egotraj_builders.clip.Truth` of video frames ``frames`` for ``action``.

        ``rectify``: the reader's :class:`~egotraj_builders.readers.aria.Rectifier` from raw images to the
        clip's, or None when the raw images are the clip's.
        """
        hand = self.instances.get("hand", {}).get("instance_id")
        return Truth(depth=self.depth(frames, rectify), instances=self.instance_maps(frames, rectify),
                     object_instance=self.instances[action["body"]]["instance_id"], hand_instance=hand,
                     span=(action["start_s"], action["end_s"]), text=action["text"])

    def trajectory(self, clip, action: dict) -> dict:
        """The true trajectory of ``clip`` (a reader's clip with this sidecar's truth attached) for ``action``.

        By the definitions of ``docs/ground_truth.md``, in the clip's first-frame camera coordinates (metres):
        the centroid of the object points visible in the clip's first frame (the truth's depth and instances,
        already mapped into the clip's pixels, with ``clip.K``) moved by the object's true motion, the rotation
        since t = 0 and ``T_first_from_t``; ``symmetric`` and ``symmetry_axis`` (local z, first-frame camera) as
        in the clip layout's ``ground_truth.json``. Poses are the upright camera's (:attr:`camera`).
        """
        from egotraj_builders.synthetic.truth import clip_truth

        if clip.truth is None or clip.truth.depth is None:
            raise ValueError(f"{self.root}: the clip has no truth attached (attach the sidecar's first)")
        body = self.instances[action["body"]]
        b = [r["name"] for r in self.gt["instances"]].index(action["body"])
        frames = np.asarray(clip.frames, int)
        cam, obj = self.camera[frames], self.objects[frames, b]
        out = clip_truth(cam, obj, clip.truth.depth[0], clip.truth.instances[0], body["instance_id"], clip.K,
                         body["category"])
        out.update(verb=action["verb"], category=body["category"], T_world_camera=cam.tolist(),
                   T_world_object=obj.tolist())
        return out
