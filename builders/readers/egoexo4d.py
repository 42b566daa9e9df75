"""Ego-Exo4D reader: takes.json + atomic descriptions -> 4-second clips at 20 fps, in the real layout.

What it reads: ``takes.json``, ``annotations/atomic_descriptions_{train,val}.json``,
``takes/<take>/frame_aligned_videos/<ego cam>_214-1.mp4`` (the ego camera found from the take's capture
cameras, not assumed to be ``aria01``), and the RGB calibration: a pinhole JSON
(``takes/<take>/calibration/<cam>_214-1.json``) or Aria's fisheye (``trajectory/online_calibration.jsonl``),
undistorted here. How it splits: the annotation file's split (train -> train, val -> validation), so
no take is in two splits. What it yields: one :class:`ClipTask` per description of the camera wearer
in the paper's scenarios (Cooking, Bike Repair, Health, Music), skipping rejected annotations.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import ClassVar

import numpy as np
from egotraj_builders.clip import Clip
from egotraj_builders.readers.common import ClipTask, as_bool, safe_key

PAPER_SCENARIOS = ("Cooking", "Bike Repair", "Health", "Music")
SPLIT_FILES = {"train": "atomic_descriptions_train.json", "validation": "atomic_descriptions_val.json"}
RGB_STREAM = "214-1"


def ego_camera(take: dict) -> str:
    """The take's ego (Aria) camera id from its capture cameras, else from its frame-aligned videos."""
    for cam in (take.get("capture") or {}).get("cameras", []):
        if as_bool(cam.get("is_ego")) and str(cam.get("device_type", "")).lower() == "aria":
            return cam["cam_id"]
    for cam_id, streams in (take.get("frame_aligned_videos") or {}).items():
        if isinstance(streams, dict) and "rgb" in streams and cam_id.startswith("aria"):
            return cam_id
    raise ValueError(f"take {take.get('take_name')}: no ego Aria camera in capture.cameras or frame_aligned_videos")


class EgoExo4DReader:
    """Ego-Exo4D takes -> 4-second clip tasks, and their frames.

    Attributes:
        STAGES: the pipeline's backends for this source (the build's defaults).
        SIDECAR_STAGES: the oracles used instead when the synthetic ground-truth sidecar is there.
    """

    STAGES: ClassVar[dict] = {"localize": {"backend": "llm"}}
    SIDECAR_STAGES: ClassVar[dict] = {"localize": {"backend": "oracle"}, "segment": {"backend": "oracle"},
                            "depth": {"backend": "oracle"}}

    def __init__(self, root: str | Path, *, window_s: float = 4.0, fps: float = 20.0,
                 scenarios: tuple[str, ...] = PAPER_SCENARIOS):
        """Check the root; ``window_s`` seconds around each description, sampled at ``fps``."""
        self.root = Path(root)
        self.window_s, self.fps, self.scenarios = float(window_s), float(fps), tuple(scenarios)
        if not (self.root / "takes.json").exists():
            raise FileNotFoundError(f"{self.root / 'takes.json'}: missing (is this an Ego-Exo4D root?)")

    # TFDS-style hooks -------------------------------------------------------------------------
    def _info(self):
        """The features the build's records have."""
        from egotraj_data.schema import hf_features

        return hf_features()

    def _split_generators(self) -> dict[str, list[ClipTask]]:
        """Tasks per split (train / validation from the annotation files); a take is in one split only."""
        takes = {t["take_uid"]: t for t in json.loads((self.root / "takes.json").read_text())}
        out: dict[str, list[ClipTask]] = {}
        for split, fname in SPLIT_FILES.items():
            path = self.root / "annotations" / fname
            if path.exists():
                out[split] = list(self._generate_examples(split, json.loads(path.read_text()), takes))
        seen: dict[str, str] = {}
        for split, tasks in out.items():
            for t in tasks:
                if seen.setdefault(t.take_uid, split) != split:
                    raise ValueError(f"take {t.take_uid} appears in both {seen[t.take_uid]} and {split}")
        return out

    def _generate_examples(self, split: str, ann: dict, takes: dict):
        """One task per kept description of the camera wearer in the paper's scenarios."""
        for take_uid, take_anns in sorted(ann.get("annotations", {}).items()):
            take = takes.get(take_uid)
            if take is None or take.get("parent_task_name") not in self.scenarios:
                continue
            cam = ego_camera(take)
            take_dir = self.root / take["root_dir"]
            rel = take["frame_aligned_videos"][cam]["rgb"]["relative_path"]
            calib = take_dir / "calibration" / f"{cam}_{RGB_STREAM}.json"
            if not calib.exists():
                calib = take_dir / "trajectory" / "online_calibration.jsonl"
            sidecar = self.root / "ground_truth" / take["take_name"]
            for a in take_anns:
                if as_bool(a.get("rejected", False)):
                    continue
                for d in a.get("descriptions", []):
                    subject = d.get("subject", d.get("narration_subject"))
                    if subject != "C":
                        continue
                    ts = float(d["timestamp"])
                    yield ClipTask(
                        source="egoexo4d", split=split, key=safe_key("egoexo4d", take["take_name"], f"{int(ts * 1000):08d}"),
                        take_uid=take_uid, take_name=take["take_name"], scenario=take["parent_task_name"],
                        text=d["text"], timestamp=ts, start_s=max(0.0, ts - self.window_s / 2),
                        end_s=ts + self.window_s / 2, media=str(take_dir / rel), calibration=str(calib),
                        sidecar=str(sidecar) if (sidecar / "gt.json").exists() else None,
                        meta={"ego_cam": cam, "unsure": as_bool(d.get("unsure", False))})

    # loading ----------------------------------------------------------------------------------
    def load_clip(self, task: ClipTask) -> Clip:
        """Frames of the task's window at ``fps``, rotated back to the sensor orientation, undistorted if
        the calibration is a fisheye, with the synthetic sidecar's truth when there is one.
        """
        import cv2

        cap = cv2.VideoCapture(task.media)
        if not cap.isOpened():
            raise FileNotFoundError(f"{task.media}: cannot open video")
        vfps = cap.get(cv2.CAP_PROP_FPS) or 30.0
        n_video = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        times = np.arange(task.start_s, task.end_s + 1e-9, 1.0 / self.fps)
        idx = np.clip(np.round(times * vfps).astype(int), 0, max(0, n_video - 1))
        frames, want, i = {}, set(idx.tolist()), 0
        while i <= max(want):
            ok, f = cap.read()
            if not ok:
                break
            if i in want:
                frames[i] = np.rot90(f[..., ::-1], k=1)  # MP4 is the sensor image rotated 90° clockwise
            i += 1
        cap.release()
        missing = sorted(want - set(frames))
        if missing:
            raise ValueError(f"{task.media}: video ends before frame {missing[0]}")
        rgb = np.stack([frames[j] for j in idx])
        K, rgb = self._intrinsics(task, rgb)
        truth = None
        if task.sidecar:
            from egotraj_builders.synthetic.sidecar import Sidecar

            sc = Sidecar(task.sidecar)
            truth = sc.truth(idx, sc.action_near(task.timestamp))
        return Clip(np.ascontiguousarray(rgb), K, times, idx, self.fps, action=task.text, timestamp=task.timestamp,
                    truth=truth)

    def _intrinsics(self, task: ClipTask, rgb: np.ndarray):
        path = Path(task.calibration)
        if path.suffix == ".json":
            c = json.loads(path.read_text())
            if c.get("model") != "pinhole":
                raise ValueError(f"{path}: unsupported calibration model {c.get('model')!r}")
            s = rgb.shape[2] / c["width"]
            K = np.array([[c["fx"] * s, 0, (c["cx"] + 0.5) * s - 0.5], [0, c["fy"] * s, (c["cy"] + 0.5) * s - 0.5],
                          [0, 0, 1.0]])
            return K, rgb
        from egotraj_builders.readers.aria import Rectifier, scale_params

        params, native = aria_rgb_calibration(path)
        rect = Rectifier(scale_params(params, rgb.shape[2] / native), (rgb.shape[2], rgb.shape[1]))
        return rect.K, np.stack([rect.image(f) for f in rgb])


def aria_rgb_calibration(path: Path) -> tuple[np.ndarray, int]:
    """FISHEYE624 parameters of ``camera-rgb`` from MPS ``online_calibration.jsonl`` (first record), and the
    native width (1408; MPS records carry no image size).
    """
    with open(path) as f:
        for line in f:
            rec = json.loads(line)
            for cam in rec.get("CameraCalibrations", []):
                if cam.get("Label") == "camera-rgb":
                    return np.asarray(cam["Projection"]["Params"], float), 1408
    raise ValueError(f"{path}: no camera-rgb calibration")
