"""The Ego-Exo4D reader on a synthetic raw root in the real layout (fisheye MP4s, MPS files, timesync), with the
ground-truth sidecar removed: selection, windows, upright frames, camera poses against the truth."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("open3d", reason="install egotraj[build]")

from egotraj_builders.readers.egoexo4d import EgoExo4DReader
from egotraj_builders.synthetic.world import TakeConfig, sample_take

from egotraj_data.geometry import geodesic_angle
from tests.builders.conftest import SMALL, release_copy


@pytest.fixture(scope="module")
def real(raw, tmp_path_factory):
    return release_copy(raw, "ee", tmp_path_factory)


def test_selection_follows_the_paper(real, tmp_path):
    ee = tmp_path / "ee"
    shutil.copytree(real, ee, ignore=shutil.ignore_patterns("*.mp4", "*.csv", "*.jsonl"))
    takes = json.loads((ee / "takes.json").read_text())
    takes[0]["parent_task_name"] = "Soccer"  # a scenario the paper drops
    (ee / "takes.json").write_text(json.dumps(takes))
    splits = EgoExo4DReader(ee)._split_generators()
    tasks = [t for ts in splits.values() for t in ts]
    assert tasks and all(t.take_uid != takes[0]["take_uid"] for t in tasks)
    texts = [t.text for t in tasks]
    assert not any("quickly" in x for x in texts)  # the rejected annotation's copy
    assert not any("carefully" in x for x in texts)  # a second accepted annotator: one annotation per take
    assert not any(x.startswith("The man") for x in texts)  # subject "O"
    assert "C scratches his head." not in texts and "C touches the chair." not in texts  # not ego-visible, unsure
    assert {t.meta["ego_cam"] for t in tasks} == {"aria01", "aria02"}
    assert len({t.key for t in tasks}) == len(tasks)
    assert all(t.end_s - t.start_s == pytest.approx(3.95) for t in tasks if t.timestamp >= 2)  # 80 steps of 0.05 s
    train = {t.take_uid for t in splits.get("train", [])}
    val = {t.take_uid for t in splits.get("validation", [])}
    assert not train & val


def test_windows_poses_and_frames_against_the_truth(real, raw):
    reader = EgoExo4DReader(real)
    tasks = [t for ts in reader._split_generators().values() for t in ts]
    assert all(t.sidecar is None for t in tasks)  # nothing of the sidecar is there to read
    for task in tasks[:3]:
        clip = reader.load_clip(task)
        samples = task.timestamp - 2 + 0.05 * np.arange(80)
        samples = samples[samples >= 0]
        np.testing.assert_array_equal(clip.frames, np.round(samples * 30).astype(int))
        np.testing.assert_allclose(clip.times, clip.frames / 30.0, atol=1e-12)  # the frames' own times
        sc = raw / "ee" / "ground_truth" / task.take_name
        with np.load(sc / "poses.npz") as z:
            cam = z["camera"][clip.frames]  # the true upright camera
        truth = np.linalg.inv(cam[0]) @ cam
        P = clip.camera_poses
        assert np.abs(P[:, :3, 3] - truth[:, :3, 3]).max() < 1e-3  # 1 mm
        assert np.degrees(geodesic_angle(P[:, :3, :3], truth[:, :3, :3])).max() < 0.05


def test_frames_are_upright_undistorted_views_of_the_scene(real, raw):
    """The first frame against a pinhole render of the scene from the true upright camera, with the clip's K."""
    import cv2
    from egotraj_builders.synthetic.render import Renderer

    reader = EgoExo4DReader(real)
    task = next(t for ts in reader._split_generators().values() for t in ts)
    clip = reader.load_clip(task)
    gt = json.loads((raw / "ee" / "ground_truth" / task.take_name / "gt.json").read_text())
    take = sample_take(gt["seed"], TakeConfig(**SMALL))
    ref = take.render(int(clip.frames[0]), Renderer(clip.K, 128, 128, ss=2), take.camera[int(clip.frames[0])]).rgb
    a, b = (cv2.GaussianBlur(x.astype(np.float32).mean(-1), (0, 0), 2.0) for x in (clip.rgb[0], ref))  # texture aliases
    inner = np.s_[8:-8, 8:-8]
    corr = np.corrcoef(a[inner].ravel(), b[inner].ravel())[0, 1]
    turned = np.corrcoef(np.rot90(a)[inner].ravel(), b[inner].ravel())[0, 1]
    assert corr > 0.8 and corr > turned + 0.3, (corr, turned)


def test_native_width_comes_from_the_calibration(real, tmp_path):
    """A 2880-pixel calibration without ImageSizes (the sensor readout) gives the same rectification."""
    from egotraj_builders.readers.mps import read_online_calibration

    reader = EgoExo4DReader(real)
    task = next(t for ts in reader._split_generators().values() for t in ts)
    cal = read_online_calibration(task.calibration)
    assert cal.width == 1408
    lines = [json.loads(x) for x in Path(task.calibration).read_text().splitlines()]
    for rec in lines:
        rec.pop("ImageSizes")
        for cam in rec["CameraCalibrations"]:
            if cam["Label"] == "camera-rgb":
                p = np.asarray(cam["Projection"]["Params"])
                p[1:3] = p[1:3] * 2 + 32  # 1408 -> 2880 readout: x2, then the 32-pixel crop back
                p[0] *= 2
                cam["Projection"]["Params"] = p.tolist()
    alt = tmp_path / "online_calibration.jsonl"
    alt.write_text("\n".join(json.dumps(r) for r in lines) + "\n")
    cal2 = read_online_calibration(alt)
    assert (cal2.width, cal2.height) == (2880, 2880)
    from dataclasses import replace

    r1 = reader.rectifier(task, 128)
    r2 = EgoExo4DReader(real).rectifier(replace(task, calibration=str(alt)), 128)
    np.testing.assert_allclose(r2.map_x, r1.map_x, atol=1e-3)
    np.testing.assert_allclose(r2.K, r1.K)


def test_without_mps_files_a_clip_has_no_given_poses(real, tmp_path):
    ee = tmp_path / "ee"
    shutil.copytree(real, ee)
    for p in ee.glob("takes/*/trajectory/closed_loop_trajectory.csv"):
        p.unlink()
    reader = EgoExo4DReader(ee)
    task = next(t for ts in reader._split_generators().values() for t in ts)
    assert reader.load_clip(task).camera_poses is None  # registration estimates them then


def test_the_sidecar_gives_a_readers_clip_its_true_trajectory(raw):
    """``Sidecar.trajectory``: the truth the raw-format accuracy benchmark scores against, in the clip's frames."""
    from egotraj_builders.build import attach_truth
    from egotraj_builders.synthetic.sidecar import Sidecar

    from egotraj_data.geometry import backproject_depth, rotvec_to_matrix

    reader = EgoExo4DReader(raw / "ee")
    task = next(t for ts in reader._split_generators().values() for t in ts)
    clip = attach_truth(reader.load_clip(task), task, reader).select(np.arange(5, 25))  # a span inside the window
    sc = Sidecar(task.sidecar)
    action = sc.action_near(task.timestamp)
    gt = sc.trajectory(clip, action)
    pts, valid = backproject_depth(clip.truth.depth[0], clip.K)
    c0 = pts[valid & (clip.truth.instances[0] == sc.instances[action["body"]]["instance_id"])].mean(0)
    np.testing.assert_allclose(gt["positions"][0], c0, atol=1e-9)  # the centroid of the clip's first frame
    with np.load(raw / "ee" / "ground_truth" / task.take_name / "poses.npz") as z:
        cam = z["camera"][clip.frames]
        obj = z["objects"][clip.frames, [r["name"] for r in sc.gt["instances"]].index(action["body"])]
    np.testing.assert_allclose(gt["camera_poses"], np.linalg.inv(cam[0]) @ cam, atol=1e-9)
    M = np.linalg.inv(cam[0]) @ obj[-1] @ np.linalg.inv(obj[0]) @ cam[0]  # the object's motion, first camera
    np.testing.assert_allclose(rotvec_to_matrix(np.asarray(gt["rotvecs"][-1])), M[:3, :3], atol=1e-6)
    np.testing.assert_allclose(gt["positions"][-1], M[:3, :3] @ c0 + M[:3, 3], atol=1e-9)
    assert len(gt["positions"]) == clip.n_frames and gt["n_visible_points"] > 0
