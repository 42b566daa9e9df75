"""Ego-Exo4D reader: takes.json + atomic descriptions -> 4-second clips at 20 fps, in the real layout.

What it reads, per take (the release's own files, nothing else):

- ``takes.json`` and ``annotations/atomic_descriptions_{train,val}.json``;
- ``takes/<take>/frame_aligned_videos/<ego cam>_214-1.mp4`` (the ego camera found from the take's capture
  cameras, not assumed to be ``aria01``): the RGB stream turned 90° clockwise from the sensor, 30 fps, at
  1408² or the 448² downscale;
- ``takes/<take>/trajectory/online_calibration.jsonl``: the RGB camera's FISHEYE624 parameters (native width
  from ``ImageSizes`` or the principal point: 1408, or the 2880 sensor readout) and ``T_Device_Camera``;
- ``takes/<take>/trajectory/closed_loop_trajectory.csv`` and ``captures/<capture>/timesync.csv``: metric
  ``T_world_device`` at 1 kHz on the device clock, and each take frame's device time (frame i is timesync row
  ``timesync_start_idx + 1 + i``). Without them a clip has no given camera poses (registration then).

Selection (the paper's ``1_get_candidate.py``): the paper's scenarios (Cooking, Bike Repair, Health, Music);
one annotation per take, the first one not ``rejected`` (the paper takes the first, rejected or not; an
annotator's own rejection is a quality flag we keep); descriptions of the camera wearer (``subject`` or
``narration_subject`` "C") that are ``ego_visible`` and not ``unsure``; a window of 80 frames at 20 fps,
``timestamp - 2 .. timestamp + 2`` s (end excluded), cut to the take. Splits: the annotation file's (train ->
train, val -> validation), so no take is in two splits. Frames come out upright (as the person saw them,
the paper's ``rot90(k=3)``), undistorted to the release's pinhole; poses are those of that upright camera.
"""

from __future__ import annotations

from pathlib import Path
from typing import ClassVar

import numpy as np
from egotraj_builders.clip import Clip
from egotraj_builders.readers.common import ClipTask, as_bool, read_json, safe_key

PAPER_SCENARIOS = ("Cooking", "Bike Repair", "Health", "Music")
SPLIT_FILES = {"train": "atomic_descriptions_train.json", "validation": "atomic_descriptions_val.json"}
RGB_STREAM = "214-1"
WINDOW_STEPS = 80  # 4 s at 20 fps, the paper's np.arange(t - 2, t + 2, 0.05)


def ego_camera(take: dict) -> str:
    """The take's ego (Aria) camera id from its capture cameras, else from its frame-aligned videos."""
    for cam in (take.get("capture") or {}).get("cameras", []):
        if as_bool(cam.get("is_ego")) and str(cam.get("device_type", "")).lower() == "aria":
            return cam["cam_id"]
    for cam_id, streams in (take.get("frame_aligned_videos") or {}).items():
        if isinstance(streams, dict) and "rgb" in streams and cam_id.startswith("aria"):
            return cam_id
    raise ValueError(f"take {take.get('take_name')}: no ego Aria camera in capture.cameras or frame_aligned_videos")


def first_accepted(annotations: list[dict]) -> dict | None:
    """The first annotation of a take that is not ``rejected`` (None when all are)."""
    return next((a for a in annotations if not as_bool(a.get("rejected", False))), None)


def kept(d: dict) -> bool:
    """The paper's description filter: subject C, visible from the ego camera, not unsure."""
    subject = d.get("subject", d.get("narration_subject"))
    return subject == "C" and as_bool(d.get("ego_visible", True)) and not as_bool(d.get("unsure", False))


class EgoExo4DReader:
    """Ego-Exo4D takes -> 4-second clip tasks, and their frames and camera poses.

    Args:
        root: the download root (``takes.json``, ``annotations/``, ``takes/``, ``captures/``).
        fps: trajectory sampling rate (the paper's 20).
        scenarios: parent task names to keep.
        pinhole_focal: focal length (pixels at 1408²) of the undistorted output; the release's 605.343.

    Attributes:
        STAGES: the pipeline's backends for this source (the build's defaults for the real release).
        SIDECAR_STAGES: the oracles used instead when the synthetic ground-truth sidecar is there.
    """

    SOURCE = "egoexo4d"
    STAGES: ClassVar[dict] = {"rigidity": {"backend": "llm"}, "localize": {"backend": "llm"},
                              "segment": {"backend": "grounded_sam"}, "depth": {"backend": "depth_anything"}}
    SIDECAR_STAGES: ClassVar[dict] = {"localize": {"backend": "oracle"}, "rigidity": {"backend": "lexicon"},
                                      "segment": {"backend": "oracle"}, "depth": {"backend": "oracle"}}

    def __init__(self, root: str | Path, *, fps: float = 20.0, scenarios: tuple[str, ...] = PAPER_SCENARIOS,
                 pinhole_focal: float = 605.343):
        """Check the root."""
        self.root = Path(root)
        self.fps, self.scenarios, self.pinhole_focal = float(fps), tuple(scenarios), float(pinhole_focal)
        if not (self.root / "takes.json").exists():
            raise FileNotFoundError(f"{self.root / 'takes.json'}: missing (is this an Ego-Exo4D root?)")
        self._cache: dict = {}

    # TFDS-style hooks -------------------------------------------------------------------------
    def _info(self):
        """The features the build's records have."""
        from egotraj_data.schema import hf_features

        return hf_features()

    def _split_generators(self) -> dict[str, list[ClipTask]]:
        """Tasks per split (train / validation from the annotation files); a take is in one split only."""
        takes = {t["take_uid"]: t for t in read_json(self.root / "takes.json")}
        out: dict[str, list[ClipTask]] = {}
        for split, fname in SPLIT_FILES.items():
            path = self.root / "annotations" / fname
            if path.exists():
                ann = read_json(path)
                if not isinstance(ann, dict) or not isinstance(ann.get("annotations"), dict):
                    raise ValueError(f"{path}: needs an 'annotations' mapping take_uid -> [annotation, ...]")
                out[split] = list(self._generate_examples(split, ann, takes, path))
        seen: dict[str, str] = {}
        for split, tasks in out.items():
            for t in tasks:
                if seen.setdefault(t.take_uid, split) != split:
                    raise ValueError(f"take {t.take_uid} appears in both {seen[t.take_uid]} and {split}")
        return out

    def _generate_examples(self, split: str, ann: dict, takes: dict, path: Path):
        """One task per kept description of the first accepted annotation of each take in the scenarios."""
        for take_uid, take_anns in sorted(ann["annotations"].items()):
            take = takes.get(take_uid)
            if take is None or take.get("parent_task_name") not in self.scenarios:
                continue
            a = first_accepted(take_anns)
            if a is None:
                continue
            keys: set[str] = set()
            for n, d in enumerate(a.get("descriptions", [])):
                if not kept(d):
                    continue
                ts = d.get("timestamp")
                if not isinstance(ts, (int, float)) or isinstance(ts, bool) or not np.isfinite(ts) or ts < 0:
                    raise ValueError(f"{path}: take {take_uid} description {n}: field 'timestamp' must be seconds "
                                     f">= 0, got {ts!r}")
                if not isinstance(d.get("text"), str) or not d["text"].strip():
                    raise ValueError(f"{path}: take {take_uid} description {n}: field 'text' must be a non-empty string")
                key = safe_key("egoexo4d", take["take_name"], f"{int(round(ts * 1000)):08d}")
                if key in keys:  # two descriptions in the same millisecond: both kept, told apart
                    key = f"{key}-{n}"
                keys.add(key)
                yield self._task(split, take, take_uid, key, d["text"], float(ts), n)

    def _task(self, split: str, take: dict, take_uid: str, key: str, text: str, ts: float, n: int) -> ClipTask:
        cam = ego_camera(take)
        take_dir = self.root / take["root_dir"]
        capture = (take.get("capture") or {}).get("root_dir")
        sidecar = self.root / "ground_truth" / take["take_name"]
        return ClipTask(
            source="egoexo4d", split=split, key=key, take_uid=take_uid, take_name=take["take_name"],
            scenario=take["parent_task_name"], text=text, timestamp=ts, start_s=max(0.0, ts - 2.0),
            end_s=ts + 2.0 - 1.0 / self.fps, media=str(take_dir / take["frame_aligned_videos"][cam]["rgb"]["relative_path"]),
            calibration=str(take_dir / "trajectory" / "online_calibration.jsonl"),
            sidecar=str(sidecar) if (sidecar / "gt.json").exists() else None,
            meta={"ego_cam": cam, "description_index": n, "trajectory": str(take_dir / "trajectory" / "closed_loop_trajectory.csv"),
                  "timesync": str(self.root / capture / "timesync.csv") if capture else None,
                  "timesync_start_idx": take.get("timesync_start_idx")})

    # loading ----------------------------------------------------------------------------------
    def load_clip(self, task: ClipTask) -> Clip:
        """The task's window: upright undistorted frames, their times, and the MPS camera poses if present."""
        from egotraj_builders.readers.video import read_frames, video_info

        times = task.timestamp - 2.0 + np.arange(WINDOW_STEPS) / self.fps
        vfps, n_video, _ = video_info(task.media)
        times = times[(times >= 0) & (times <= (n_video - 1) / vfps)]
        if len(times) < 2:
            raise ValueError(f"{task.media}: the window {task.timestamp:.2f} ± 2 s holds {len(times)} frame(s) of "
                             f"the {n_video / vfps:.1f} s video")
        idx = np.round(times * vfps).astype(int)
        frames = read_frames(task.media, idx)
        rect = self.rectifier(task, frames.shape[2])
        rgb = np.stack([rect.image(np.ascontiguousarray(np.rot90(f, k=1))) for f in frames])  # MP4 -> sensor
        poses = self._camera_poses(task, idx, rect)
        return Clip(rgb, rect.K, idx / vfps, idx, self.fps, T_world_camera=poses, action=task.text,
                    timestamp=task.timestamp, key=task.key, take=task.take_uid)

    def rectifier(self, task: ClipTask, width: int | None = None):
        """The map from the take's sensor-orientation fisheye frames to the clip's upright pinhole frames."""
        from egotraj_builders.readers.aria import Rectifier, rescale_rgb_params, scale_params
        from egotraj_builders.readers.mps import read_online_calibration

        if width is None:
            from egotraj_builders.readers.video import video_info

            width = video_info(task.media)[2][0]
        key = ("rect", task.calibration, width)
        if key not in self._cache:
            cal = read_online_calibration(task.calibration)
            params = scale_params(rescale_rgb_params(cal.params, cal.width), width / 1408)
            self._cache[key] = (Rectifier(params, (width, width), f_out=self.pinhole_focal * width / 1408,
                                          upright=True), cal.T_device_camera)
        return self._cache[key][0]

    def _camera_poses(self, task: ClipTask, idx: np.ndarray, rect) -> np.ndarray | None:
        """Upright camera poses (F, 4, 4) in the MPS world, or None without MPS trajectory / timesync."""
        from egotraj_builders.readers.mps import interpolate_poses, read_closed_loop, read_timesync

        traj, sync, start = task.meta.get("trajectory"), task.meta.get("timesync"), task.meta.get("timesync_start_idx")
        if not traj or not Path(traj).exists() or not sync or not Path(sync).exists() or start is None:
            return None
        if ("traj", traj) not in self._cache:
            self._cache[("traj", traj)] = read_closed_loop(traj)
        t_ns, T_world_device = self._cache[("traj", traj)]
        cam = task.meta["ego_cam"]
        rows = range(int(start) + 1, int(start) + 2 + int(idx.max()))
        frame_ns = read_timesync(sync, f"{cam}_{RGB_STREAM}_capture_timestamp_ns", rows)[idx]
        T_device_camera = self._cache[("rect", task.calibration, rect.out_size[0])][1]
        T_wd = interpolate_poses(t_ns, T_world_device, frame_ns, where=traj)
        return T_wd @ T_device_camera @ rect.camera_from_sensor()
