"""What readers yield: picklable clip descriptions, and the synthetic ground-truth sidecar reader."""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from egotraj_data.conventions import DEPTH_SCALE_MM


@dataclass(frozen=True)
class ClipTask:
    """One clip to build: where its frames are and what it describes. Times in seconds (take clock)."""

    source: str
    split: str
    key: str
    take_uid: str
    take_name: str
    scenario: str
    text: str
    timestamp: float
    start_s: float
    end_s: float
    media: str  # MP4 (Ego-Exo4D) or clip tar (HOT3D)
    calibration: str | None = None
    sidecar: str | None = None
    object_name: str | None = None
    meta: dict = field(default_factory=dict, hash=False, compare=False)


def safe_key(*parts) -> str:
    """A schema-valid key from parts: letters, digits, '_' and '-' only (dots would merge samples)."""
    return "_".join(re.sub(r"[^A-Za-z0-9-]+", "-", str(p)).strip("-") for p in parts)


def as_bool(v) -> bool:
    """Ego-Exo4D flags come as bools or as "0"/"1" strings (also "true"/"false")."""
    if isinstance(v, str):
        return v.strip().lower() in ("1", "true", "yes")
    return bool(v)


class Sidecar:
    """The synthetic ``ground_truth/<name>/`` folder: poses, depth, instance maps, actions."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        self.gt = json.loads((self.root / "gt.json").read_text())
        with np.load(self.root / "poses.npz", allow_pickle=False) as z:
            self.camera, self.objects = z["camera"], z["objects"]
        self.instances = {r["name"]: r for r in self.gt["instances"]}

    def depth(self, frames) -> np.ndarray:
        import cv2

        out = [cv2.imread(str(self.root / "depth" / f"{i:06d}.png"), cv2.IMREAD_UNCHANGED) for i in frames]
        d = np.stack(out).astype(np.float32) / DEPTH_SCALE_MM
        d[d <= 0] = np.nan
        return d

    def instance_maps(self, frames) -> np.ndarray:
        import cv2

        return np.stack([cv2.imread(str(self.root / "instances" / f"{i:06d}.png"), cv2.IMREAD_UNCHANGED)
                         for i in frames])

    def action_near(self, timestamp: float) -> dict:
        return min(self.gt["actions"], key=lambda a: abs(a["timestamp"] - timestamp))

    def extras(self, frames, action: dict, *, rot90: int = 0) -> dict:
        """Oracle inputs for frames (video indices): depth, object mask, hand masks, action span."""
        inst = self.instance_maps(frames)
        obj = self.instances[action["body"]]["instance_id"]
        hand = self.instances.get("hand", {}).get("instance_id")
        out = {"gt_depth": self.depth(frames), "gt_instances": inst, "gt_mask": inst[0] == obj,
               "gt_dynamic": (inst == hand) if hand is not None else None,
               "gt_span": (action["start_s"], action["end_s"]), "gt_action": action,
               "gt_object_instance": obj}
        return out
