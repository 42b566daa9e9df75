"""Aria Machine Perception Services outputs, read without projectaria-tools.

Aria Machine Perception Services outputs, read without projectaria-tools: the online calibration and the
closed-loop trajectory (metric ``T_world_device`` on the device clock).

``online_calibration.jsonl``: one JSON object per line, ``tracking_timestamp_us`` and ``CameraCalibrations``
(``Label``, ``Projection`` {``Name``: ``FisheyeRadTanThinPrism``, ``Params``: 15 numbers},
``T_Device_Camera`` {``Translation``: [x, y, z], ``UnitQuaternion``: [w, [x, y, z]]}), optionally a record-level
``ImageSizes`` {label: [w, h]}. ``closed_loop_trajectory.csv``: ``tracking_timestamp_us``, ``tx_world_device`` ..
``tz_world_device`` (metres), ``qx_world_device`` .. ``qw_world_device`` (x, y, z, w column order), 1 kHz.
Quaternions are converted to the schema's scalar-last order at this boundary.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from egotraj_data.geometry import quat_to_matrix, se3

TRAJECTORY_COLUMNS = ("tracking_timestamp_us", "tx_world_device", "ty_world_device", "tz_world_device",
                      "qx_world_device", "qy_world_device", "qz_world_device", "qw_world_device")
#: Aria RGB image widths a calibration can describe: the 2880² sensor readout or the recorded 1408² image
RGB_WIDTHS = (1408, 2880)


@dataclass(frozen=True)
class CameraCalibration:
    """One camera of an online calibration record.

    One camera of an online calibration record: FISHEYE624 parameters for ``width`` x ``height`` pixels and
    ``T_device_camera`` (4, 4), metres.
    """

    label: str
    params: np.ndarray
    width: int
    height: int
    T_device_camera: np.ndarray


def _pose_from_mps(d: dict, where: str) -> np.ndarray:
    try:
        w, (x, y, z) = d["UnitQuaternion"]
        t = np.asarray(d["Translation"], float)
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(f"{where}: T_Device_Camera needs Translation [x, y, z] and UnitQuaternion [w, [x, y, z]] "
                         f"({type(e).__name__}: {e})") from None
    q = np.array([x, y, z, w], float)
    return se3(quat_to_matrix(q / np.linalg.norm(q)), t)


def _native_width(params: np.ndarray, sizes: dict | None, label: str, where: str) -> tuple[int, int]:
    """The image size an online calibration's parameters are for.

    The calibration's image size: ``ImageSizes`` when the record has it, else the Aria RGB width whose
    centre the principal point is near (within 8 %); an error naming the file otherwise.
    """
    if sizes and label in sizes:
        w, h = (int(v) for v in sizes[label])
        return w, h
    cx = float(params[1] if len(params) == 15 else params[2])
    best = min(RGB_WIDTHS, key=lambda w: abs(cx - (w - 1) / 2))
    if abs(cx - (best - 1) / 2) > 0.08 * best:
        raise ValueError(f"{where}: {label} principal point x {cx:.1f} fits no Aria RGB image width "
                         f"{RGB_WIDTHS}; add ImageSizes to the record")
    return best, best


def read_online_calibration(path: str | Path, label: str = "camera-rgb") -> CameraCalibration:
    """The first record's calibration of camera ``label`` (Ego-Exo4D's RGB intrinsics do not change)."""
    path = Path(path)
    try:
        with open(path) as f:
            for n, line in enumerate(f, 1):
                if not line.strip():
                    continue
                rec = json.loads(line)
                for cam in rec.get("CameraCalibrations", []):
                    if cam.get("Label") != label:
                        continue
                    where = f"{path} line {n}"
                    proj = cam.get("Projection", {})
                    if proj.get("Name") != "FisheyeRadTanThinPrism":
                        raise ValueError(f"{where}: {label} projection {proj.get('Name')!r} is not "
                                         "FisheyeRadTanThinPrism (FISHEYE624)")
                    params = np.asarray(proj.get("Params", []), float)
                    if params.shape != (15,):
                        raise ValueError(f"{where}: {label} needs 15 FISHEYE624 Params, got {params.shape[0]}")
                    w, h = _native_width(params, rec.get("ImageSizes"), label, where)
                    return CameraCalibration(label, params, w, h, _pose_from_mps(cam.get("T_Device_Camera", {}), where))
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: missing (the take's MPS online calibration)") from None
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not JSON lines ({e})") from None
    raise ValueError(f"{path}: no {label} calibration in any record")


def read_closed_loop(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """``(t_ns (N,) int64 device clock, T_world_device (N, 4, 4))`` from ``closed_loop_trajectory.csv``."""
    path = Path(path)
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        missing = [c for c in TRAJECTORY_COLUMNS if c not in (reader.fieldnames or [])]
        if missing:
            raise ValueError(f"{path}: missing column(s) {missing}")
        rows = [[r[c] for c in TRAJECTORY_COLUMNS] for r in reader]
    if len(rows) < 2:
        raise ValueError(f"{path}: {len(rows)} pose row(s); a trajectory needs at least 2")
    try:
        a = np.asarray(rows, dtype=np.float64)
    except ValueError as e:
        raise ValueError(f"{path}: non-numeric pose values ({e})") from None
    order = np.argsort(a[:, 0], kind="stable")
    a = a[order]
    t_ns = np.round(a[:, 0] * 1000).astype(np.int64)
    q = a[:, 4:8] / np.linalg.norm(a[:, 4:8], axis=1, keepdims=True)
    return t_ns, se3(quat_to_matrix(q), a[:, 1:4])


def interpolate_poses(t_ns: np.ndarray, poses: np.ndarray, query_ns: np.ndarray, *, max_gap_ns: int = 50_000_000,
                      where: str = "trajectory") -> np.ndarray:
    """Poses at ``query_ns``: translation linear, rotation by slerp between the two nearest samples.

    Raises ``ValueError`` naming ``where`` when a query lies outside the samples or between two samples more
    than ``max_gap_ns`` apart (a tracking dropout: no pose is invented there).
    """
    from scipy.spatial.transform import Rotation, Slerp

    q = np.asarray(query_ns, dtype=np.int64)
    if q.min() < t_ns[0] or q.max() > t_ns[-1]:
        raise ValueError(f"{where}: frame times [{q.min()}, {q.max()}] ns lie outside the trajectory's "
                         f"[{t_ns[0]}, {t_ns[-1]}] ns")
    hi = np.clip(np.searchsorted(t_ns, q, side="left"), 1, len(t_ns) - 1)
    lo = hi - 1
    gap = t_ns[hi] - t_ns[lo]
    if np.any(gap > max_gap_ns):
        raise ValueError(f"{where}: a frame falls in a {int(gap.max()) / 1e6:.0f} ms gap of the trajectory")
    a = np.where(gap > 0, (q - t_ns[lo]) / np.maximum(gap, 1), 0.0)
    out = np.empty((len(q), 4, 4))
    for i, (j, k, w) in enumerate(zip(lo, hi, a)):
        rot = Slerp([0.0, 1.0], Rotation.from_matrix(poses[[j, k], :3, :3]))([w]).as_matrix()[0]
        out[i] = se3(rot, (1 - w) * poses[j, :3, 3] + w * poses[k, :3, 3])
    return out


def read_timesync(path: str | Path, column: str, rows: range) -> np.ndarray:
    """The ``column`` values (int, e.g. ``aria01_214-1_capture_timestamp_ns``) of ``rows`` of ``timesync.csv``."""
    path = Path(path)
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        if column not in (reader.fieldnames or []):
            raise ValueError(f"{path}: no column '{column}' (has {', '.join((reader.fieldnames or [])[:6])}, ...)")
        values = [r[column] for r in reader]
    if rows.stop > len(values):
        raise ValueError(f"{path}: the take's rows run to {rows.stop - 1}, the file has {len(values)}")
    try:
        return np.asarray([int(float(values[i])) for i in rows], dtype=np.int64)
    except ValueError:
        raise ValueError(f"{path}: column '{column}' has empty or non-numeric values in the take's rows") from None
