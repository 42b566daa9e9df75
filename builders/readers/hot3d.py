"""HOT3D readers: the HOT3D-Clips tar layout, and the full-sequence CSV layout (poses; images via VRS).

Clips: ``clip_splits.json`` names the clips with ground truth (``train``); each
``<split>_aria/clip-%06d.tar`` holds per-frame ``image_214-1.jpg``, ``cameras.json``
(``T_world_from_camera``, calibration) and ``objects.json`` (``T_world_from_object``, modal masks as
RLE). A clip yields 4-second windows; the manipulated object of a window is the one with the largest
displacement (paper appendix). HOT3D has no descriptions: they come from the LLM backend (or, for
the synthetic set, its sidecar). Quaternions are w-first here (``quaternion_wxyz``) and converted.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import ClassVar

import numpy as np
from egotraj_builders.clip import Clip
from egotraj_builders.readers.common import ClipTask, safe_key

from egotraj_data.errors import MissingExtraError
from egotraj_data.geometry import quat_to_matrix, se3, wxyz_to_xyzw
from egotraj_data.shards import iter_samples

STREAM = "214-1"
VIDEO_FPS = 30.0


def pose_from_dict(d: dict) -> np.ndarray:
    """``{"quaternion_wxyz", "translation_xyz"}`` -> 4x4 (w-first converted to the schema's xyzw)."""
    q = wxyz_to_xyzw(np.asarray(d["quaternion_wxyz"], float))
    return se3(quat_to_matrix(q / np.linalg.norm(q)), np.asarray(d["translation_xyz"], float))


def rle_decode(rle: list[int], height: int, width: int) -> np.ndarray:
    """HOT3D-Clips RLE: row-major ``[start, length, ...]`` with 1-based starts (``clip_util``)."""
    flat = np.zeros(height * width, dtype=bool)
    r = np.asarray(rle, dtype=np.int64)
    for s, n in zip(r[0::2] - 1, r[1::2]):
        flat[s : s + n] = True
    return flat.reshape(height, width)


def read_clip_tar(path: str | Path) -> list[dict]:
    """Frames of a clip tar, in order: ``{"image": bytes, "cameras": dict, "objects": dict | None, "info": dict}``."""
    frames = {}
    for s in iter_samples(path):  # rejects absolute / '..' member names, never unpickles
        if s["__key__"].startswith("__"):
            continue
        i = int(s["__key__"])
        frames[i] = {"image": s.get(f"image_{STREAM}.jpg"), "cameras": json.loads(s["cameras.json"]),
                     "objects": json.loads(s["objects.json"]) if "objects.json" in s else None,
                     "info": json.loads(s.get("info.json", b"{}"))}
    if not frames:
        raise ValueError(f"{path}: no frames")
    return [frames[i] for i in sorted(frames)]


def object_tracks(frames: list[dict]) -> dict[str, np.ndarray]:
    """BOP id -> (F, 4, 4) ``T_world_from_object`` (first instance), for objects posed in every frame."""
    ids = set(frames[0]["objects"] or {})
    for f in frames:
        ids &= set(f["objects"] or {})
    return {b: np.stack([pose_from_dict(f["objects"][b][0]["T_world_from_object"]) for f in frames]) for b in sorted(ids)}


def manipulated_object(tracks: dict[str, np.ndarray]) -> tuple[str, float]:
    """The object with the largest displacement from its initial position (paper appendix)."""
    disp = {b: float(np.linalg.norm(T[:, :3, 3] - T[0, :3, 3], axis=1).max()) for b, T in tracks.items()}
    best = max(disp, key=disp.get)
    return best, disp[best]


class Hot3DClipsReader:
    """HOT3D-Clips tars -> 4-second window tasks, and their frames with ground-truth camera and object poses.

    Selection (the paper's appendix and ``eval/2_get_manipulated_object.py``): Aria clips only (Quest 3 clips,
    mono cameras without the RGB stream, are skipped and counted in :attr:`skipped`); one 4 s window per
    5 s clip (centred); its manipulated object is the one that moves farthest from where it started, and the
    window is kept only if that is at least ``min_displacement_m``. Frames come out upright and undistorted
    (the RGB stream is FISHEYE624, sensor orientation); the modal masks and the amodal box are mapped with the
    same rectifier; camera poses are those of the upright camera, object poses HOT3D's.

    Args:
        root: the HOT3D-Clips root (``clip_splits.json``, ``train_aria/clip-%06d.tar``).
        window_s, fps: window length and sampling rate (the paper's 4 s at 20 fps).
        split: the dataset split the windows go to (HOT3D is the test set).
        min_displacement_m: the least displacement of the manipulated object (the paper's 0.10 m).
        pinhole_focal: focal length (pixels at 1408²) of the undistorted output; the release's 605.343.

    Attributes:
        STAGES: the pipeline's backends for this source: the description (and its span) from the LLM, the
            dataset's mask, its poses for the camera and the object (no tracking, no registration).
        SIDECAR_STAGES: the oracles used instead when the synthetic ground-truth sidecar is there.
    """

    SOURCE = "hot3d"
    STAGES: ClassVar[dict] = {"describe": {"backend": "llm"}, "localize": {"backend": "description"},
                              "rigidity": {"backend": "lexicon"}, "segment": {"backend": "given"},
                              "depth": {"backend": "depth_anything"},
                              "track": {"backend": "none"}, "camera": {"backend": "given"},
                              "calibrate": {"backend": "none"}, "motion": {"backend": "given"},
                              "curate": {"drop_out_of_frame": False}}
    SIDECAR_STAGES: ClassVar[dict] = {"describe": {"backend": "oracle"}, "localize": {"backend": "oracle"},
                                      "depth": {"backend": "oracle"}}

    def __init__(self, root: str | Path, *, window_s: float = 4.0, fps: float = 20.0, split: str = "test",
                 min_displacement_m: float = 0.10, pinhole_focal: float = 605.343):
        """Check the root."""
        self.root = Path(root)
        self.window_s, self.fps, self.split = float(window_s), float(fps), split
        self.min_displacement_m, self.pinhole_focal = float(min_displacement_m), float(pinhole_focal)
        if not (self.root / "clip_splits.json").exists():
            raise FileNotFoundError(f"{self.root / 'clip_splits.json'}: missing (is this a HOT3D-Clips root?)")
        self.skipped: dict[str, int] = {}

    def _split_generators(self) -> dict[str, list[ClipTask]]:
        """The kept windows of every Aria clip with ground truth (``clip_splits.json`` ``train``), as one split."""
        path = self.root / "clip_splits.json"
        try:
            splits = json.loads(path.read_text())
            devices = splits["train"]
        except (json.JSONDecodeError, KeyError, TypeError) as e:
            raise ValueError(f"{path}: needs {{'train': {{'Aria': [clip ids], ...}}}} ({type(e).__name__}: {e})") from None
        tasks = []
        for device, ids in sorted(devices.items()):  # the clips with object ground truth
            if device != "Aria":
                if ids:
                    self.skipped[f"{device} clips"] = self.skipped.get(f"{device} clips", 0) + len(ids)
                continue
            for cid in ids:
                tar = self.root / "train_aria" / f"clip-{int(cid):06d}.tar"
                if not tar.exists():
                    self.skipped["missing tars"] = self.skipped.get("missing tars", 0) + 1
                    continue
                tasks.extend(self._generate_examples(tar, int(cid)))
        return {self.split: tasks}

    def _generate_examples(self, tar: Path, cid: int):
        """One task per window whose most displaced object moves at least ``min_displacement_m``."""
        frames = read_clip_tar(tar)
        n = len(frames)
        win = int(round(self.window_s * VIDEO_FPS))
        count = max(1, n // win)
        offset = (n - count * win) // 2
        sidecar = self.root / "ground_truth" / f"clip-{cid:06d}"
        seq = frames[0]["info"].get("sequence_id", f"clip{cid}")
        for w in range(count):
            a = offset + w * win
            sub = frames[a : min(n, a + win)]
            tracks = object_tracks(sub)
            if not tracks:
                self.skipped["windows without posed objects"] = self.skipped.get("windows without posed objects", 0) + 1
                continue
            bop, disp = manipulated_object(tracks)
            if disp < self.min_displacement_m:
                self.skipped["windows moving < min_displacement_m"] = self.skipped.get(
                    "windows moving < min_displacement_m", 0) + 1
                continue
            name = sub[0]["objects"][bop][0].get("object_name", f"object_{bop}")
            yield ClipTask(source="hot3d", split=self.split, key=safe_key("hot3d", f"{cid:06d}", f"{w:02d}"),
                           take_uid=seq, take_name=f"clip-{cid:06d}", scenario="HOT3D", text="",
                           timestamp=(a + len(sub) / 2) / VIDEO_FPS, start_s=a / VIDEO_FPS,
                           end_s=(a + len(sub) - 1) / VIDEO_FPS, media=str(tar), object_name=name,
                           sidecar=str(sidecar) if (sidecar / "gt.json").exists() else None,
                           meta={"bop_id": bop, "displacement_m": disp, "clip_id": cid})

    def load_clip(self, task: ClipTask) -> Clip:
        """The window's upright frames, the object's masks and box, camera and object poses."""
        import cv2

        frames = read_clip_tar(task.media)
        times = task.start_s + np.arange(int(round((task.end_s - task.start_s) * self.fps)) + 1) / self.fps
        idx = np.clip(np.round(times * VIDEO_FPS).astype(int), 0, len(frames) - 1)
        raw = np.stack([cv2.imdecode(np.frombuffer(frames[i]["image"], np.uint8), cv2.IMREAD_COLOR)[..., ::-1]
                        for i in idx])
        rect = self.rectifier(task, frames[idx[0]]["cameras"][STREAM]["calibration"], raw.shape[2], task.media)
        bop = task.meta["bop_id"]
        inst0 = frames[idx[0]]["objects"][bop][0]
        masks = np.stack([rect.mask(_modal_mask(frames[i]["objects"][bop][0], raw.shape[1:3])) for i in idx])
        box = inst0.get("boxes_amodal", {}).get(STREAM)
        T_wc = np.stack([pose_from_dict(frames[i]["cameras"][STREAM]["T_world_from_camera"]) for i in idx])
        T_wo = np.stack([pose_from_dict(frames[i]["objects"][bop][0]["T_world_from_object"]) for i in idx])
        return Clip(np.stack([rect.image(f) for f in raw]), rect.K, idx / VIDEO_FPS, idx, self.fps, mask=masks[0],
                    masks=masks, T_world_camera=T_wc @ rect.camera_from_sensor(), T_world_object=T_wo,
                    object_name=task.object_name, timestamp=task.timestamp, box=None if box is None else rect.box(box),
                    key=task.key, take=task.take_uid)

    def rectifier(self, task: ClipTask, calib: dict | None = None, width: int | None = None, where: str = ""):
        """The map from the clip tar's sensor-orientation fisheye images to the clip's upright pinhole frames."""
        import cv2
        from egotraj_builders.readers.aria import Rectifier, scale_params

        if calib is None or width is None:
            f0 = read_clip_tar(task.media)[0]
            calib = f0["cameras"][STREAM]["calibration"]
            width = cv2.imdecode(np.frombuffer(f0["image"], np.uint8), cv2.IMREAD_COLOR).shape[1]
        kind, p = str(calib.get("projection_model_type", "")), np.asarray(calib.get("projection_params", []), float)
        if not kind.endswith("FISHEYE624") or len(p) not in (15, 16):
            raise ValueError(f"{where or task.media}: camera {STREAM} field 'projection_model_type' must be "
                             f"CameraModelType.FISHEYE624 with 15 or 16 parameters, got {kind!r} with {len(p)}")
        params = scale_params(p, width / float(calib["image_width"]))
        return Rectifier(params, (width, width), f_out=self.pinhole_focal * width / 1408, upright=True)


def _modal_mask(instance: dict, shape: tuple[int, int]) -> np.ndarray:
    """The instance's modal mask in the RGB stream (all False where HOT3D has none: not visible)."""
    m = instance.get("masks_modal", {}).get(STREAM)
    return rle_decode(m["rle"], m["height"], m["width"]) if m else np.zeros(shape, bool)


# --------------------------------------------------------------------------- full-sequence CSV layout
def read_pose_csv(path: str | Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``dynamic_objects.csv`` / ``headset_trajectory.csv`` -> uid -> (timestamps ns (N,), T_world_x (N, 4, 4)).

    Columns ``object_uid, timestamp[ns], t_wo_x[m], t_wo_y[m], t_wo_z[m], q_wo_w, q_wo_x, q_wo_y, q_wo_z``
    (quaternion w-first, converted to the schema's xyzw).
    """
    rows: dict[str, list] = {}
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        need = {"object_uid", "timestamp[ns]", "t_wo_x[m]", "t_wo_y[m]", "t_wo_z[m]", "q_wo_w", "q_wo_x", "q_wo_y",
                "q_wo_z"}
        missing = need - set(reader.fieldnames or [])
        if missing:
            raise ValueError(f"{path}: missing column(s) {sorted(missing)}")
        for r in reader:
            if r["t_wo_x[m]"] == "":
                continue
            rows.setdefault(r["object_uid"], []).append(
                (int(r["timestamp[ns]"]), [float(r[k]) for k in ("t_wo_x[m]", "t_wo_y[m]", "t_wo_z[m]")],
                 [float(r[k]) for k in ("q_wo_w", "q_wo_x", "q_wo_y", "q_wo_z")]))
    out = {}
    for uid, rs in rows.items():
        rs.sort(key=lambda r: r[0])
        ts = np.array([r[0] for r in rs], dtype=np.int64)
        q = wxyz_to_xyzw(np.array([r[2] for r in rs]))
        out[uid] = (ts, se3(quat_to_matrix(q / np.linalg.norm(q, axis=1, keepdims=True)), np.array([r[1] for r in rs])))
    return out


class Hot3DSequenceReader:
    """A full HOT3D sequence folder (``P0003_c701bd11/``): poses from the CSVs, 4 s windows at 20 fps.

    Images live in ``recording.vrs``; reading them needs ``pip install 'egotraj[aria]'`` (the ``vrs``
    package). Window selection and trajectories use only the CSVs.
    """

    def __init__(self, seq_dir: str | Path, *, window_s: float = 4.0, fps: float = 20.0):
        self.dir = Path(seq_dir)
        self.window_s, self.fps = float(window_s), float(fps)
        self.objects = read_pose_csv(self.dir / "dynamic_objects.csv")
        headset = read_pose_csv(self.dir / "headset_trajectory.csv")
        if len(headset) != 1:
            raise ValueError(f"{self.dir / 'headset_trajectory.csv'}: expected one headset uid, got {len(headset)}")
        self.headset_ts, self.headset = next(iter(headset.values()))

    def windows(self) -> list[dict]:
        """Non-overlapping 4 s windows: sample times (ns), headset poses, the manipulated object and its poses."""
        t0, t1 = int(self.headset_ts[0]), int(self.headset_ts[-1])
        step = int(1e9 / self.fps)
        win = int(self.window_s * 1e9)
        out = []
        for start in range(t0, t1 - win + 1, win):
            ts = np.arange(start, start + win, step)
            tracks = {uid: _nearest(tsu, T, ts) for uid, (tsu, T) in self.objects.items()
                      if tsu[0] <= ts[0] and tsu[-1] >= ts[-1]}
            if not tracks:
                continue
            uid, disp = manipulated_object(tracks)
            out.append({"timestamps_ns": ts, "T_world_device": _nearest(self.headset_ts, self.headset, ts),
                        "object_uid": uid, "T_world_object": tracks[uid], "displacement_m": disp})
        return out

    def images(self, timestamps_ns: np.ndarray, stream: str = STREAM) -> np.ndarray:
        """RGB frames (sensor orientation) nearest to ``timestamps_ns``, from ``recording.vrs`` via pyvrs.

        Warning: VRS record times are the device clock, HOT3D's CSVs use TIME_CODE; without
        projectaria-tools' time-domain mapping the two are aligned by their first samples. Untested
        here (no VRS file or ``vrs`` wheel on the development machine).
        """
        try:
            from pyvrs import SyncVRSReader  # the `vrs` distribution
        except ImportError as e:
            raise MissingExtraError("reading recording.vrs needs: pip install 'egotraj[aria]'") from e
        reader = SyncVRSReader(str(self.dir / "recording.vrs"))
        recs = reader.filtered_by_fields(stream_ids={stream}, record_types={"data"})
        times = np.array([int(r.timestamp * 1e9) for r in recs], dtype=np.int64)
        if not len(times):
            raise ValueError(f"{self.dir / 'recording.vrs'}: no data records in stream {stream}")
        times += int(self.headset_ts[0]) - int(times[0])
        pick = np.clip(np.searchsorted(times, timestamps_ns), 0, len(times) - 1)
        return np.stack([np.asarray(recs[int(i)].image_blocks[0]) for i in pick])


def _nearest(ts: np.ndarray, T: np.ndarray, query: np.ndarray) -> np.ndarray:
    i = np.clip(np.searchsorted(ts, query), 1, len(ts) - 1)
    i -= (query - ts[i - 1]) < (ts[i] - query)
    return T[i]
