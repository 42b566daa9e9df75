"""Write synthetic takes in the real Ego-Exo4D layout (``egotraj synth egoexo4d``).

``takes.json``, ``annotations/atomic_descriptions_{train,val}.json`` (real nesting and field names,
flags as bools and as "0"/"1" strings, ``subject`` and ``narration_subject`` both used, a rejected
annotation, other-subject, not-ego-visible and unsure descriptions that readers must skip),
``takes/<take_name>/frame_aligned_videos/<ego cam>_214-1.mp4`` (30 fps, square: the FISHEYE624 sensor image
turned 90° clockwise, as the real MP4 is), ``takes/<take_name>/trajectory/online_calibration.jsonl`` (native
1408² RGB parameters, ``T_Device_Camera``) and ``closed_loop_trajectory.csv`` (1 kHz ``T_world_device``, device
clock), ``captures/<capture>/timesync.csv`` (each take frame's device time) and the ``ground_truth/`` sidecar
(depth and instances in the sensor's fisheye pixels). Nothing the real release lacks is written outside
``ground_truth/``.
"""

from __future__ import annotations

import uuid
from dataclasses import replace
from pathlib import Path

import numpy as np
from egotraj_builders.synthetic import aria_device as aria
from egotraj_builders.synthetic.io import Mp4Writer, write_bytes, write_json
from egotraj_builders.synthetic.render import Renderer
from egotraj_builders.synthetic.sidecar import write_frame_truth, write_take_truth
from egotraj_builders.synthetic.world import OTHER_SCENARIOS, PAPER_SCENARIOS, TakeConfig, sample_take
from tqdm import tqdm

TASK_IDS = {"Cooking": 1000, "Health": 2000, "Bike Repair": 4000, "Music": 5000, "Basketball": 6000,
            "Rock Climbing": 7000, "Soccer": 8000, "Dance": 9000}
TASKS = {"Cooking": "Cooking an Omelet", "Health": "Covid-19 Rapid Antigen Test", "Bike Repair": "Remove a Wheel",
         "Music": "Playing Guitar", "Basketball": "Basketball Drills", "Rock Climbing": "Los_Andes_V1",
         "Soccer": "Soccer Drills", "Dance": "Dance Choreography"}
UNIVERSITIES = ("cmu", "fair", "georgiatech", "iiith", "indiana", "minnesota", "nus", "sfu", "uniandes", "unc")
RGB_STREAM = "214-1"


def _uid(rng: np.random.Generator) -> str:
    return str(uuid.UUID(bytes=rng.bytes(16), version=4))


def _flag(value: bool, rng: np.random.Generator):
    """Ego-Exo4D stores flags as bools or as "0"/"1" strings; write both."""
    return value if rng.random() < 0.5 else ("1" if value else "0")


def _take_entry(k: int, rng, scenario: str, cam: str) -> dict:
    univ = UNIVERSITIES[int(rng.integers(len(UNIVERSITIES)))]
    slug = scenario.lower().replace(" ", "")
    capture = f"{univ}_{slug}_{k:03d}"
    take_name = f"{capture}_{int(rng.integers(1, 9))}"
    take_uid = _uid(rng)
    rel = f"frame_aligned_videos/{cam}_{RGB_STREAM}.mp4"
    stream = lambda sid, label: {"cam_id": cam, "stream_id": sid, "readable_stream_id": label,  # noqa: E731
                                 "clip_uid": _uid(rng), "relative_path": f"frame_aligned_videos/{cam}_{sid}.mp4"}
    videos = {cam: {"rgb": {**stream(RGB_STREAM, "camera-rgb"), "relative_path": rel},
                    "slam-left": stream("1201-1", "slam-left"), "slam-right": stream("1201-2", "slam-right"),
                    "et": stream("211-1", "et")},
              "cam01": {"0": {"cam_id": "cam01", "stream_id": "0", "readable_stream_id": "0", "clip_uid": _uid(rng),
                              "relative_path": "frame_aligned_videos/cam01.mp4"}},
              "collage": {"0": {"relative_path": "ego_preview.mp4"}},
              "best_exo": {"0": {"clip_uid": None, "relative_path": None}}}
    cameras = [{"cam_id": cam, "is_ego": True, "has_walkaround": False, "includes_audio": True,
                "device_type": "aria", "relative_path": f"videos/{cam}.vrs", "video_artifact_uid": _uid(rng)},
               {"cam_id": "cam01", "is_ego": False, "has_walkaround": True, "includes_audio": False,
                "device_type": "hero10", "relative_path": "videos/cam01.mp4", "video_artifact_uid": _uid(rng)}]
    tid = TASK_IDS[scenario]
    return {
        "root_dir": f"takes/{take_name}", "take_name": take_name, "take_uid": take_uid, "take_idx": k,
        "participant_uid": int(rng.integers(100, 999)), "is_dropped": False, "objects": [], "best_exo": "cam01",
        "task_start_sec": None, "task_end_sec": None, "task_name": TASKS[scenario], "task_id": tid + 1,
        "parent_task_id": tid, "parent_task_name": scenario, "is_narrated": False,
        "physical_setting_uid": _uid(rng), "timesync_start_idx": 0, "timesync_end_idx": 0, "validated": True,
        "frame_aligned_videos": videos, "university_name": univ, "university_id": univ,
        "capture_uid": _uid(rng), "take_timing_uid": _uid(rng), "timesync_uid": _uid(rng),
        "capture": {"capture_name": capture, "capture_uid": _uid(rng), "university_name": univ,
                    "root_dir": f"captures/{capture}", "cameras": cameras, "has_trajectory": False,
                    "has_gaze": False, "timesync_validated": True},
        "has_trimmed_vrs": False, "vrs_relative_path": f"{cam}_noimagestreams.vrs",
    }


def _descriptions(take, rng) -> list[dict]:
    out = []
    for a in take.actions:
        subj_key = "subject" if rng.random() < 0.5 else "narration_subject"
        out.append({"text": a.text, "timestamp": round(a.timestamp, 5), subj_key: "C",
                    "ego_visible": _flag(True, rng), "unsure": _flag(False, rng),
                    "best_exo": {"raw_cam_id": "1", "cam_id": "cam01"}})
    # what readers must skip (the paper's selection): someone else's action, one the ego camera does not see,
    # and one the annotator was unsure of
    mid = round(float(take.duration_s / 2), 5)
    out.append({"text": "The man X looks at the table.", "timestamp": mid, "subject": "O",
                "ego_visible": _flag(True, rng), "unsure": _flag(False, rng), "best_exo": None})
    out.append({"text": "C scratches his head.", "timestamp": mid + 0.1, "subject": "C",
                "ego_visible": _flag(False, rng), "unsure": _flag(False, rng), "best_exo": None})
    out.append({"text": "C touches the chair.", "timestamp": mid + 0.2, "narration_subject": "C",
                "ego_visible": _flag(True, rng), "unsure": _flag(True, rng), "best_exo": None})
    return sorted(out, key=lambda d: d["timestamp"])


def _annotations(take, rng, k: int) -> list[dict]:
    """The take's annotation list.

    The take's annotation list: a rejected one first for odd takes, then the accepted one, and for every
    third take a second accepted annotator's copy (readers use one annotation per take: the first accepted).
    """
    annotation = {"annotation_uid": _uid(rng), "annotator_id": str(int(rng.integers(10**6))),
                  "rejected": False, "reject_reason": None, "descriptions": _descriptions(take, rng)}

    def copy(text_from: str, text_to: str, **kw) -> dict:
        return {**annotation, "annotation_uid": _uid(rng), "annotator_id": str(int(rng.integers(10**6))), **kw,
                "descriptions": [dict(d, text=d["text"].replace(text_from, text_to, 1),
                                      timestamp=round(d["timestamp"] + 0.0004, 5)) for d in annotation["descriptions"]]}

    out = [annotation]
    if k % 2 == 1:
        out.insert(0, copy("C ", "C quickly ", rejected=True, reject_reason="low quality"))
    if k % 3 == 0:
        out.append(copy("C ", "C carefully "))
    return out


def write_egoexo4d(out: Path, takes: int, seed: int, config: TakeConfig | None = None, *,
                   val_fraction: float = 0.25, progress: bool = True) -> dict:
    """Write ``takes`` synthetic takes under ``out``; returns a summary (take names per split)."""
    if takes < 1:
        raise ValueError(f"--takes must be >= 1, got {takes}")
    cfg = config or TakeConfig()
    out = Path(out)
    root_rng = np.random.default_rng([seed, 4])
    entries, ann = [], {"train": {}, "val": {}}
    n_val = round(takes * val_fraction) if takes > 1 else 0
    val_idx = set(root_rng.permutation(takes)[: max(n_val, 1 if takes > 1 else 0)].tolist())
    for k in tqdm(range(takes), desc="synth egoexo4d takes", disable=not progress):
        rng = np.random.default_rng([seed, 5, k])
        other = takes >= 5 and k % 5 == 4  # a non-paper scenario that readers must drop
        scen = OTHER_SCENARIOS[k % len(OTHER_SCENARIOS)] if other else PAPER_SCENARIOS[int(rng.integers(4))]
        cam = "aria02" if k % 3 == 2 else "aria01"
        entry = _take_entry(k, rng, scen, cam)
        take = sample_take(int(rng.integers(2**31)), replace(cfg, actions=1 if other else cfg.actions))
        entry["timesync_start_idx"] = 5 + 3 * k  # the capture's rows before this take
        entry["timesync_end_idx"] = entry["timesync_start_idx"] + take.n_frames + 1
        entry["capture"]["has_trajectory"] = True
        _write_take_media(out, entry, take, cam, progress)
        entries.append(entry)
        split = "val" if k in val_idx else "train"
        ann[split][entry["take_uid"]] = _annotations(take, rng, k)
    write_json(out / "takes.json", entries)
    for split, split_anns in ann.items():
        cam_map = {e["take_uid"]: {"1": "cam01"} for e in entries if e["take_uid"] in split_anns}
        write_json(out / "annotations" / f"atomic_descriptions_{split}.json",
                   {"ds": "egotraj-synthetic-v1", "take_cam_id_map": cam_map, "annotations": split_anns})
    return {"takes": [e["take_name"] for e in entries],
            "val": sorted(entries[i]["take_name"] for i in val_idx)}


def _write_take_media(out: Path, entry: dict, take, cam: str, progress: bool) -> None:
    c = take.config
    take_dir = out / entry["root_dir"]
    size = c.width
    renderer = Renderer(np.eye(3), size, size, ss=c.supersample, threads=c.threads, fisheye=aria.rgb_params(size),
                        valid_radius=aria.RGB_VALID_RADIUS_1408 * size / 1408)
    sensor = aria.sensor_poses(take.camera)
    gt_root = out / "ground_truth" / entry["take_name"]
    write_take_truth(gt_root, take, {"take_uid": entry["take_uid"], "ego_cam": cam,
                                     "video": f"{entry['root_dir']}/frame_aligned_videos/{cam}_{RGB_STREAM}.mp4",
                                     "raw_camera": {"model": "FISHEYE624", "params": aria.rgb_params(size).tolist(),
                                                    "image_orientation": "sensor", "width": size, "height": size}},
                     sensor=sensor)
    _write_mps(take_dir / "trajectory", take)
    _write_timesync(out / entry["capture"]["root_dir"] / "timesync.csv", take, cam, entry)
    video = Mp4Writer(take_dir / "frame_aligned_videos" / f"{cam}_{RGB_STREAM}.mp4", (size, size), c.fps,
                      c.video_codec)
    try:
        for i in tqdm(range(take.n_frames), desc=f"render {entry['take_name']}", leave=False, disable=not progress):
            frame = take.render(i, renderer, sensor[i])
            video.write(np.rot90(frame.rgb, k=-1))  # sensor -> MP4: 90 degrees clockwise
            write_frame_truth(gt_root, i, frame)
    finally:
        video.close()


def device_ns(take, times_s: np.ndarray) -> np.ndarray:
    """Device-clock nanoseconds of take times (seconds): the device clock runs from a fixed origin."""
    return aria.DEVICE_CLOCK_ORIGIN_NS + np.round(np.asarray(times_s) * 1e9).astype(np.int64)


def _write_mps(folder: Path, take) -> None:
    """MPS outputs of the take: a 1 kHz closed-loop trajectory (0.2 s beyond either end) and the calibration."""
    t = np.arange(-0.2, take.duration_s + 0.2, 0.001)
    us = device_ns(take, t) // 1000
    write_bytes(folder / "closed_loop_trajectory.csv", aria.closed_loop_csv(us, aria.device_poses(take.head.poses(t))).encode())
    write_bytes(folder / "online_calibration.jsonl", aria.online_calibration_lines([int(us[0]), int(us[len(us) // 2])]).encode())


def _write_timesync(path: Path, take, cam: str, entry: dict) -> None:
    """The capture's ``timesync.csv``: the take's frames are rows ``timesync_start_idx + 1 .. end_idx - 1``."""
    start = entry["timesync_start_idx"]
    n_rows = start + take.n_frames + 2
    frame_times = (np.arange(n_rows) - start - 1) / take.config.fps  # row start + 1 is take frame 0
    ns = device_ns(take, frame_times)
    col = f"{cam}_{RGB_STREAM}_capture_timestamp_ns"
    lines = [f"{cam}_pts,{cam}_frame_number,{col},cam01_pts,cam01_frame_number"]
    lines += [f"{r / 30:.6f},{r},{ns[r]},{r / 30:.6f},{r}" for r in range(n_rows)]
    write_bytes(path, ("\n".join(lines) + "\n").encode())
